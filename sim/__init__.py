"""The simulated THORMANG3-class humanoid: MuJoCo model, servo and sensor model, motions,
virtual mallet with ground truth, reaction hooks.

    from sim import SimConfig, Simulator
    s = Simulator(SimConfig(seed=1))
    sample = s.step()          # one 8 ms control cycle: .t .q .qd .tau .q_des, (29,) each
    hid = s.hit("r_arm_wr_p_link", intensity="hard")

Per-joint arrays are in :data:`sim.robot.JOINTS` order: ascending THORMANG3 ID (1..29).
See docs/sim.md.
"""

from . import robot
from .config import MOTIONS, SimConfig
from .hitspec import DEFAULT_INTENSITY, INTENSITIES, HitMode, HitSpec, Intensity
from .mallet import (
    HIT_HORIZON,
    INTENSITY_IMPULSE,
    INTENSITY_SPEED,
    MAX_PENDING_HITS,
    HitCapacityError,
    HitForce,
    HitForceHook,
    HitRecord,
    intensity_of,
)
from .model import build_mjcf, build_model
from .robot import JOINTS, JointInfo, joint_by_id, joint_by_name
from .simulator import Sample, Simulator

__all__ = [
    "DEFAULT_INTENSITY",
    "HIT_HORIZON",
    "INTENSITIES",
    "INTENSITY_IMPULSE",
    "INTENSITY_SPEED",
    "JOINTS",
    "MAX_PENDING_HITS",
    "MOTIONS",
    "HitCapacityError",
    "HitForce",
    "HitForceHook",
    "HitMode",
    "HitRecord",
    "HitSpec",
    "Intensity",
    "JointInfo",
    "Sample",
    "SimConfig",
    "Simulator",
    "build_mjcf",
    "build_model",
    "intensity_of",
    "joint_by_id",
    "joint_by_name",
    "robot",
]
