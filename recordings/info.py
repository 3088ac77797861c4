"""What a recording is made of: the writer's settings, the session description that becomes
the `session` metadata record, and what the writer reads of a cycle."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np

from . import schemas as S

__all__ = [
    "FORMAT_VERSION",
    "CycleLike",
    "SessionInfo",
    "WriterConfig",
    "jsonable",
    "session_metadata",
    "to_json",
    "to_ns",
]

Compression = Literal["zstd", "lz4", "none"]
FORMAT_VERSION = "1"


@dataclass(frozen=True)
class WriterConfig:
    """How a recording is written. Rates and intervals in Hz and s."""

    queue_cycles: int = 1000  # cycles buffered for the writer thread (8 s at 125 Hz), then drops
    queue_actions: int = 1000  # operator actions buffered (commands are rate-bounded upstream)
    flush_interval: float = 1.0  # s of wall time between chunk flushes: what a SIGKILL can lose
    scene_hz: float = 30.0  # /tf, /scene colour changes and /mujoco/qpos (decimated)
    scene_refresh: float = 1.0  # s between full /scene messages even without a change
    flag_hold: float = 0.5  # s a flagged link stays coloured in /scene after its flag ends
    poll_interval: float = 0.1  # s of wall time between looks at the session's events/hits
    chunk_size: int = 16 * 1024 * 1024  # bytes; chunks normally close at each flush
    compression: Compression = "zstd"

    def __post_init__(self) -> None:
        for name in ("queue_cycles", "queue_actions", "chunk_size"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}: must be >= 1, got {getattr(self, name)!r}")
        for name in ("flush_interval", "scene_hz", "scene_refresh", "poll_interval"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)!r}")
        if self.compression not in ("zstd", "lz4", "none"):
            raise ValueError(f"compression: {self.compression!r} is not zstd, lz4 or none")


@dataclass(frozen=True)
class SessionInfo:
    """What the `session` metadata record says, and what the 3D topics need.

    `joints` have `.id .name .link .servo .lower .upper .velocity` (column order);
    `settings` is the complete detector (and reaction) settings in force;
    `model` a `mujoco.MjModel` (None: no /tf, /scene, /mujoco/qpos), `model_xml` its MJCF.
    """

    robot: str
    joints: Sequence[Any]
    settings: Mapping[str, Any]
    version: str
    control_dt: float
    source: str = "sim"
    model: Any = None
    model_xml: str | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)


class CycleLike(Protocol):
    """What the writer reads of a cycle (`app.cycle.Cycle`): `t` s, `index`, `wall_time` s,
    `sample` (.q .qd .tau .q_des (n,), .qpos (nq,) or None), `out` (detector StepOutput),
    `planned` (n,) bool, `stop_latched`."""

    t: float
    index: int
    wall_time: float
    sample: Any
    out: Any
    planned: np.ndarray
    stop_latched: bool


def session_metadata(info: SessionInfo, start_wall_ns: int, scene_hz: float) -> dict[str, str]:
    """The `session` metadata record: MCAP metadata is str → str, so values are JSON text."""
    joints = [
        {
            "id": int(j.id),
            "name": str(j.name),
            "link": str(getattr(j, "link", "")),
            "servo": str(getattr(j, "servo", "")),
            "lower": _finite(getattr(j, "lower", None)),
            "upper": _finite(getattr(j, "upper", None)),
            "velocity": _finite(getattr(j, "velocity", None)),
        }
        for j in info.joints
    ]
    meta = {
        "format_version": FORMAT_VERSION,
        "robot": info.robot,
        "version": info.version,
        "source": info.source,
        "control_dt": repr(float(info.control_dt)),
        "joint_names": json.dumps([j["name"] for j in joints]),
        "joint_ids": json.dumps([j["id"] for j in joints]),
        "joints": json.dumps(joints, allow_nan=False),
        "detector": json.dumps(jsonable(info.settings), allow_nan=False),
        "start_wall_time_ns": str(int(start_wall_ns)),
        "clock": "session time: log times and header stamps are integer ns of the session clock",
        "scene_hz": repr(float(scene_hz)),
        "model": S.ATTACHMENT_MODEL if info.model_xml else "",
    }
    for k, v in info.extra.items():
        meta[str(k)] = v if isinstance(v, str) else json.dumps(jsonable(v), allow_nan=False)
    return meta


def _finite(v: Any) -> float | None:
    return float(v) if v is not None and np.isfinite(v) else None


def jsonable(value: Any) -> Any:
    """JSON-safe: numpy to Python, tuples to lists, non-finite floats to None."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def to_ns(t: float) -> int:
    return round(float(t) * 1e9)


def to_json(obj: Any) -> bytes:
    """Compact JSON, NaN/inf as null; an object JSON does not know (an enum, a path) is
    written as its `str` rather than failing the recording."""
    return json.dumps(jsonable(obj), allow_nan=False, separators=(",", ":"), default=str).encode()
