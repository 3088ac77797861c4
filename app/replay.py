"""`ArraySource`: a replay of recorded joint signals held in memory.

The MCAP replay of the recordings issue reads a file into these arrays (or
streams them the same way); the loop sees a `Source` of kind "replay" with no
`Controls`, so hits and teleoperation are refused (HTTP 409).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from app.sources import JointSpec, SourceCycle, SourceKind

__all__ = ["ArraySource"]


class ArraySource:
    """Replays `(T, n)` arrays of position (rad), velocity (rad/s), torque (N·m) and desired
    position (rad) at times `t` `(T,)` (s), once or in a loop.

    `qpos` `(T, model.nq)` is optional (for drawing). Looping shifts the clock so
    that session time keeps increasing.
    """

    kind: SourceKind = "replay"

    def __init__(
        self,
        joints: Sequence[JointSpec],
        t: np.ndarray,
        q: np.ndarray,
        qd: np.ndarray,
        tau: np.ndarray,
        q_des: np.ndarray,
        *,
        qpos: np.ndarray | None = None,
        model: Any = None,
        links: Sequence[str] = (),
        loop: bool = False,
    ) -> None:
        self._joints = tuple(joints)
        n = len(self._joints)
        self._t = np.asarray(t, dtype=float)
        if self._t.ndim != 1 or len(self._t) < 2 or np.any(np.diff(self._t) <= 0):
            raise ValueError("t must be an increasing (T,) array with T >= 2")
        arrays = {"q": q, "qd": qd, "tau": tau, "q_des": q_des}
        for name, a in arrays.items():
            if np.shape(a) != (len(self._t), n):
                raise ValueError(f"{name} must have shape {(len(self._t), n)}, got {np.shape(a)}")
        self._q, self._qd, self._tau, self._q_des = (
            np.asarray(a, dtype=float) for a in arrays.values()
        )
        self._qpos = None if qpos is None else np.asarray(qpos, dtype=float)
        self._model = model
        self._links = tuple(links) or tuple(dict.fromkeys(j.link for j in self._joints))
        self._loop = loop
        self._dt = float(np.median(np.diff(self._t)))
        self._k = 0
        self._offset = 0.0

    @property
    def joints(self) -> tuple[JointSpec, ...]:
        return self._joints

    @property
    def links(self) -> tuple[str, ...]:
        return self._links

    @property
    def model(self) -> Any:
        return self._model

    @property
    def dt(self) -> float:
        return self._dt

    def next_cycle(self) -> SourceCycle | None:
        k = self._k
        if k == len(self._t):
            if not self._loop:
                return None
            self._offset += self._t[-1] - self._t[0] + self._dt
            k = 0
        self._k = k + 1
        return SourceCycle(
            t=float(self._t[k] + self._offset),
            q=self._q[k],
            qd=self._qd[k],
            tau=self._tau[k],
            q_des=self._q_des[k],
            qpos=None if self._qpos is None else self._qpos[k],
        )

    def close(self) -> None:
        pass
