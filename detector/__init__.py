"""Collision detection for position-controlled humanoids from joint signals alone.

The detector of Ramirez-Serrano & Moghaddasi, "Real-time Collision Detection
for Position-Controlled Humanoid Robots", as specified in
`shared/spec/detector.md` (see docs/detector.md for the equation-to-code map).
numpy/scipy only; no I/O.

    from detector import DetectorConfig, Detector, detect
    det = Detector(DetectorConfig(), n_joints=29)
    out = det.step(q, qd, tau, q_des)        # each (n,), rad, rad/s, N·m, rad
    series = detect(Q, QD, TAU, QDES, cfg)   # each (T, n)
"""

from .batch import detect
from .config import DetectorConfig, Fill, Fusion, Mode, ResidualTorque, Update, signal_settings
from .core import Detector
from .events import CollisionEvent, EventConfig, EventJoint, EventTracker, PlannedContact
from .hampel import MAD_SCALE, HampelResult, hampel_filter
from .output import Series, StepOutput

__all__ = [
    "MAD_SCALE",
    "CollisionEvent",
    "Detector",
    "DetectorConfig",
    "EventConfig",
    "EventJoint",
    "EventTracker",
    "Fill",
    "Fusion",
    "HampelResult",
    "Mode",
    "PlannedContact",
    "ResidualTorque",
    "Series",
    "StepOutput",
    "Update",
    "detect",
    "hampel_filter",
    "signal_settings",
]
