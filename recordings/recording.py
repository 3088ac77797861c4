"""A recorded session in memory: what every reader produces and every consumer takes.

Our own MCAP files (`recordings.reader`) and robot bags (`recordings.bags`)
are both read into a `Recording`; replay (`recordings.replay`) and offline
evaluation (`jointguard evaluate`) only ever see this form, so they work the
same whatever the file was.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["RecordedJoint", "Recording"]


@dataclass(frozen=True)
class RecordedJoint:
    """One joint of a recording, in column order. `id` is the robot's joint ID where the
    file names one (THORMANG3 IDs for our files), else the column index + 1."""

    id: int
    name: str
    link: str = ""
    servo: str = ""
    lower: float = -np.inf
    upper: float = np.inf
    velocity: float = np.inf


@dataclass(frozen=True)
class Recording:
    """Joint signals of a whole recording, one row per control cycle.

    Attributes:
        path: where it was read from.
        robot: robot name ("THORMANG3" for our simulator; the bag's or "unknown").
        joints: `(n,)` joints in column order.
        t: `(T,)` s on the recording's clock, strictly increasing.
        q, qd, tau, q_des: `(T, n)` rad, rad/s, N·m, rad. A signal the file lacks is
            filled as documented by the reader (and named in `notes`).
        qpos: `(T, nq)` MuJoCo generalised positions for drawing, or None.
        flags: `(T, n)` bool, the final collision flags the recording's detector
            raised, or None when the file holds none (a robot bag).
        settings: the complete detector settings in force when recorded (the
            `DetectorConfig.to_dict()` form), or {} when unknown.
        hits: ground truth of virtual hits (`GET /api/hits` objects), if any.
        events: collision events as recorded (`GET /api/events` objects), if any.
        operator: operator actions as recorded (the `/operator` messages), if any.
        metadata: the `session` metadata record (and anything else the file said).
        notes: human-readable remarks on fallbacks taken while reading.
        complete: False when the file was cut short (a killed writer) and read up to the cut.
    """

    path: str
    robot: str
    joints: tuple[RecordedJoint, ...]
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    q_des: np.ndarray
    qpos: np.ndarray | None = None
    flags: np.ndarray | None = None
    settings: Mapping[str, Any] = field(default_factory=dict)
    hits: Sequence[Mapping[str, Any]] = ()
    events: Sequence[Mapping[str, Any]] = ()
    operator: Sequence[Mapping[str, Any]] = ()
    metadata: Mapping[str, Any] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    complete: bool = True

    def __post_init__(self) -> None:
        n, length = len(self.joints), len(self.t)
        if np.ndim(self.t) != 1:
            raise ValueError(f"t must be (T,), got shape {np.shape(self.t)}")
        for name in ("q", "qd", "tau", "q_des"):
            if np.shape(getattr(self, name)) != (length, n):
                shape = np.shape(getattr(self, name))
                raise ValueError(f"{name} must have shape {(length, n)}, got {shape}")
        if self.flags is not None and np.shape(self.flags) != (length, n):
            raise ValueError(f"flags must have shape {(length, n)}, got {np.shape(self.flags)}")

    @property
    def n_cycles(self) -> int:
        return len(self.t)

    @property
    def duration(self) -> float:
        """s from the first to the last cycle."""
        return float(self.t[-1] - self.t[0]) if len(self.t) > 1 else 0.0

    @property
    def dt(self) -> float:
        """The median control period, s."""
        return float(np.median(np.diff(self.t))) if len(self.t) > 1 else 0.0

    @property
    def joint_ids(self) -> list[int]:
        return [j.id for j in self.joints]
