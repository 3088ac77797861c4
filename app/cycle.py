"""One control cycle as the loop hands it to the sinks, and its `GET /api/state` form.

A `Cycle` is immutable once published: sinks on other threads may keep it. Its
JSON is built lazily, once, by whichever consumer asks first (never the loop).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.sources import JointSpec, SourceCycle

__all__ = ["Cycle", "jsonable_array", "state_dict"]


@dataclass(frozen=True, eq=False)
class Cycle:
    """Everything known about control cycle `index` at session time `t` (s).

    `out` is the detector's `StepOutput`; `planned` and `held` are `(n,)` bool in
    `joints` order.
    """

    index: int
    t: float
    sample: SourceCycle
    out: Any
    planned: np.ndarray
    held: np.ndarray
    stop_latched: bool
    policy: str
    source: str
    joints: Sequence[JointSpec]
    wall_time: float = 0.0  # s since the epoch when the loop published the cycle
    # Robot-obstacle contacts in progress or ended within the last 0.5 s (`GET /api/contacts`
    # objects, docs/obstacles.md); the state object has `contacts` only when there are any.
    contacts: tuple[dict[str, Any], ...] = ()
    # (n,) bool: joints whose conditions have held violated long enough for the view's
    # orange (`web.colors.Attention`); None: every joint with a condition violated now.
    attention: np.ndarray | None = None
    _cache: dict[str, Any] = field(default_factory=dict, repr=False)

    def state(self) -> dict[str, Any]:
        """The `GET /api/state` object (JSON-safe: non-finite numbers are null)."""
        s = self._cache.get("state")
        if s is None:
            s = self._cache["state"] = state_dict(self)
        return s

    def state_json(self) -> str:
        """`state()` as JSON text, cached so that every stream client shares one encoding.

        One joint at a time: `json.dumps` holds the GIL for its whole call (about 0.3 ms
        for 29 joints, up to 0.5 ms), which the loop thread then waits out; between
        joints' calls (about 10 µs each) the interpreter can hand the GIL over."""
        s = self._cache.get("json")
        if s is None:
            state = self.state()
            rest = json.dumps({k: v for k, v in state.items() if k != "joints"}, allow_nan=False)
            joints = ", ".join([json.dumps(j, allow_nan=False) for j in state["joints"]])
            s = self._cache["json"] = f'{rest[:-1]}, "joints": [{joints}]}}'
        return s


def jsonable_array(a: np.ndarray) -> list[Any]:
    """`a.tolist()` with NaN and ±inf as None (JSON has no non-finite numbers)."""
    a = np.asarray(a)
    if a.dtype.kind == "f":
        bad = ~np.isfinite(a)
        if bad.any():
            a = a.astype(object)
            a[bad] = None
    return a.tolist()


def state_dict(c: Cycle) -> dict[str, Any]:
    out, s = c.out, c.sample
    cols = {
        "position": jsonable_array(s.q),
        "velocity": jsonable_array(s.qd),
        "torque": jsonable_array(s.tau),
        "desired": jsonable_array(s.q_des),
        "values": jsonable_array(out.values),
        "thresholds": jsonable_array(out.thresholds),
        "conditions": np.asarray(out.conditions, dtype=bool).tolist(),
        "collision": np.asarray(out.collision, dtype=bool).tolist(),
        "fault": np.asarray(out.fault, dtype=bool).tolist(),
        "ranges": jsonable_array(out.ranges),
        "excess_torque": jsonable_array(out.excess_torque),
        "filtered_torque": jsonable_array(out.filtered_torque),
        "residual": jsonable_array(out.residual),
        "residual_flag": np.asarray(out.residual_flag, dtype=bool).tolist(),
        "residual_limit": jsonable_array(out.residual_limit),
        "outliers": np.asarray(out.outliers, dtype=int).tolist(),
        "planned": c.planned.tolist(),
        "held": c.held.tolist(),
    }
    recorded = getattr(s, "recorded_collision", None)  # a replay of flags recorded earlier
    if recorded is not None:
        cols["recorded_collision"] = np.asarray(recorded, dtype=bool).tolist()
    keys = list(cols)
    rows = zip(*cols.values())
    joints = [
        {"id": j.id, "name": j.name, **dict(zip(keys, row))} for j, row in zip(c.joints, rows)
    ]
    collision = cols["collision"]
    return {
        "t": c.t,
        "cycle": c.index,
        "wall_time": c.wall_time,
        "ready": bool(out.ready),
        "source": c.source,
        "policy": c.policy,
        "stop_latched": c.stop_latched,
        "collision": any(collision),
        "collided": [j.id for j, f in zip(c.joints, collision) if f],
        "held": [j.name for j, h in zip(c.joints, cols["held"]) if h],
        "joints": joints,
        **({"t_recording": s.t_recording} if hasattr(s, "t_recording") else {}),
        **({"contacts": list(c.contacts)} if c.contacts else {}),
        **(
            {"recorded_collided": [j.id for j, f in zip(c.joints, recorded) if f]}
            if recorded is not None
            else {}
        ),
    }
