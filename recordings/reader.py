"""`read_recording(path) -> Recording`: a jointguard MCAP file read back in one pass.

Finished files and files cut short by a killed writer are read alike: the
records are read in one pass up to the end or the cut (`recordings.mcapfile`),
so an unfinished file gives everything up to its last flushed chunk
(`complete=False`, and `notes` says where it stopped). `/joint_states`,
`/joint_commands` and `/detector` are matched cycle by cycle on their header
stamps; a cycle one of them lacks (the cut fell between them) is left out.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from . import schemas as S
from .cdr import CdrError, decode_many
from .errors import NotJointguard, RecordingError
from .mcapfile import RawRecording, is_jointguard, read_raw
from .recording import RecordedJoint, Recording

__all__ = ["RawRecording", "is_jointguard", "read_raw", "read_recording"]

_JOINT_STATE = ["string[]", "float64[]", "float64[]", "float64[]"]
_DETECTOR = [
    "bool", "bool", "string[]", "int32[]",
    *["float64[]"] * 6, *["bool[]"] * 6, "float64[]", "float64[]",
]  # fmt: skip
_QPOS = ["float64[]"]


def read_recording(path: str | Path) -> Recording:
    """Our MCAP recording as a `Recording` (see `recordings.recording`).

    Raises `RecordingError` (a `ValueError`) naming the file and the problem for a
    file that is not MCAP, is empty, holds no joint states, or has a message that
    does not decode.
    """
    raw = read_raw(path)
    p = raw.path
    how = "damaged" if raw.finished else "cut short"  # a finished file's end is intact
    lost_channels = (
        f"{raw.orphans} messages of channels defined in damaged bytes dropped "
        f"({raw.damaged[0] if raw.damaged else raw.cut})"
    )
    if not raw.messages.get(S.TOPIC_STATES) and raw.orphans:
        raise RecordingError(p, f"no {S.TOPIC_STATES} message read: {lost_channels}")
    if not raw.complete and not raw.messages.get(S.TOPIC_STATES):
        raise RecordingError(p, f"{how} before any {S.TOPIC_STATES} message ({raw.cut})")
    if S.METADATA_SESSION not in raw.metadata and S.TOPIC_DETECTOR not in raw.encodings:
        raise NotJointguard(
            p, "not a jointguard recording (no 'session' metadata, no /detector): a robot bag?"
        )
    notes: list[str] = []
    if not raw.complete and raw.finished:
        notes.append(f"damaged file (it was finished): read up to the damage ({raw.cut})")
    elif not raw.complete:
        notes.append(f"unfinished file (no summary): read up to the cut ({raw.cut})")
    if raw.damaged:
        which = "; ".join(raw.damaged[:3]) + (" ..." if len(raw.damaged) > 3 else "")
        notes.append(
            f"damaged file: {len(raw.damaged)} damaged part(s) skipped, their messages lost"
            f" ({which})"
        )
    if raw.orphans:
        notes.append(f"damaged file: {lost_channels}")
    if "recovery" in raw.metadata:
        rec = raw.metadata["recovery"]
        notes.append(f"recovered from {rec.get('from', '?')} (cut: {rec.get('cut') or 'none'})")
    states = raw.messages.get(S.TOPIC_STATES, [])
    if not states:
        raise RecordingError(p, f"no {S.TOPIC_STATES} messages: nothing to read")
    meta = _decode_metadata(raw.metadata.get(S.METADATA_SESSION, {}))
    if not meta:
        notes.append("no 'session' metadata: joints named from /joint_states, IDs by column")

    t_ns, (names, q, qd, tau) = _decode(p, S.TOPIC_STATES, states, _JOINT_STATE)
    n = len(names)
    for label, a in (("velocity", qd), ("effort", tau)):
        if a.shape[1] != n:
            raise RecordingError(
                p, f"{S.TOPIC_STATES}: {label} has {a.shape[1]} values for {n} joints"
            )
    cmds = raw.messages.get(S.TOPIC_COMMANDS, [])
    if cmds:
        c_ns, (_, q_des, _, _) = _decode(p, S.TOPIC_COMMANDS, cmds, _JOINT_STATE)
        if q_des.shape[1] != n:
            raise RecordingError(
                p, f"{S.TOPIC_COMMANDS}: {q_des.shape[1]} positions for {n} joints"
            )
    else:
        c_ns, q_des = t_ns, q.copy()
        notes.append("no /joint_commands: desired positions taken as the measured ones")

    det = raw.messages.get(S.TOPIC_DETECTOR, [])
    d_ns, flags = None, None
    if det:
        d_ns, fields = _decode(p, S.TOPIC_DETECTOR, det, _DETECTOR)
        flags = fields[13]
        if flags.shape[1] != n:
            raise RecordingError(p, f"{S.TOPIC_DETECTOR}: {flags.shape[1]} flags for {n} joints")
    else:
        notes.append("no /detector: no recorded flags")

    keep_ns = np.unique(t_ns)
    if len(keep_ns) != len(t_ns):
        notes.append(f"{len(t_ns) - len(keep_ns)} duplicate /joint_states stamps dropped")
    keep_ns = np.intersect1d(keep_ns, c_ns)
    if d_ns is not None:
        keep_ns = np.intersect1d(keep_ns, d_ns)
    lost = len(np.unique(t_ns)) - len(keep_ns)
    if lost:
        notes.append(f"{lost} cycle(s) without all of states, commands and detector left out")
    if len(keep_ns) == 0:
        raise RecordingError(p, "no cycle has both joint states and joint commands")

    def pick(ns: np.ndarray, a: np.ndarray) -> np.ndarray:
        _, first = np.unique(ns, return_index=True)  # the first message of a stamp
        u = ns[first]
        return a[first][np.searchsorted(u, keep_ns)]

    q, qd, tau = pick(t_ns, q), pick(t_ns, qd), pick(t_ns, tau)
    q_des = pick(c_ns, q_des)
    if flags is not None and d_ns is not None:
        flags = pick(d_ns, flags).astype(bool)

    qpos = _qpos(p, raw, keep_ns, notes)
    joints = _joints(meta, names)
    model_xml = raw.attachments.get(S.ATTACHMENT_MODEL)
    if model_xml is not None:
        meta["model_xml"] = model_xml.decode("utf-8", "replace")
    return Recording(
        path=str(p),
        robot=str(meta.get("robot", "unknown")),
        joints=joints,
        t=keep_ns.astype(np.float64) / 1e9,
        q=q,
        qd=qd,
        tau=tau,
        q_des=q_des,
        qpos=qpos,
        flags=flags,
        settings=_settings(meta.get("detector")),
        hits=_latest(p, raw, S.TOPIC_HITS, "hit_id"),
        events=_latest(p, raw, S.TOPIC_EVENTS, "event_id"),
        operator=[
            _json(p, S.TOPIC_OPERATOR, ts, b) for ts, b in raw.messages.get(S.TOPIC_OPERATOR, [])
        ],
        metadata=meta,
        notes=tuple(notes),
        complete=raw.complete,
    )


def _decode(p: Path, topic: str, msgs: list[tuple[int, bytes]], kinds: list[str]):
    try:
        return decode_many([b for _, b in msgs], kinds)
    except CdrError as e:
        raise RecordingError(p, f"{topic}: a message does not decode ({e})") from None


def _decode_metadata(meta: Mapping[str, str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in meta.items():
        try:
            out[k] = json.loads(v)
        except (json.JSONDecodeError, TypeError):
            out[k] = v
    if isinstance(out.get("robot"), int | float):
        out["robot"] = meta["robot"]
    return out


def _joints(meta: Mapping[str, Any], names: list[str]) -> tuple[RecordedJoint, ...]:
    listed = meta.get("joints")
    if isinstance(listed, list) and [j.get("name") for j in listed] == list(names):

        def num(v: Any, default: float) -> float:
            return default if v is None else float(v)

        return tuple(
            RecordedJoint(
                id=int(j["id"]),
                name=str(j["name"]),
                link=str(j.get("link", "")),
                servo=str(j.get("servo", "")),
                lower=num(j.get("lower"), -np.inf),
                upper=num(j.get("upper"), np.inf),
                velocity=num(j.get("velocity"), np.inf),
            )
            for j in listed
        )
    return tuple(RecordedJoint(id=i + 1, name=str(nm)) for i, nm in enumerate(names))


def _settings(d: Any) -> dict[str, Any]:
    """The `DetectorConfig.to_dict()` part of the recorded settings."""
    if not isinstance(d, Mapping):
        return {}
    import dataclasses

    from detector import DetectorConfig

    fields = {f.name for f in dataclasses.fields(DetectorConfig)}
    return {k: v for k, v in d.items() if k in fields}


def _qpos(p: Path, raw: RawRecording, keep_ns: np.ndarray, notes: list[str]) -> np.ndarray | None:
    msgs = raw.messages.get(S.TOPIC_QPOS, [])
    if not msgs:
        return None
    ns, (qpos,) = _decode(p, S.TOPIC_QPOS, msgs, _QPOS)
    order = np.argsort(ns, kind="stable")
    ns, qpos = ns[order], qpos[order]
    # Recorded at the 3D rate: each cycle takes the newest sample at or before it.
    idx = np.clip(np.searchsorted(ns, keep_ns, side="right") - 1, 0, len(ns) - 1)
    return qpos[idx]


def _json(p: Path, topic: str, t_ns: int, data: bytes) -> dict[str, Any]:
    try:
        obj = json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise RecordingError(
            p, f"{topic}: message at log time {t_ns} ns is not JSON ({e})"
        ) from None
    if not isinstance(obj, dict):
        raise RecordingError(p, f"{topic}: message at log time {t_ns} ns is not a JSON object")
    return obj


def _latest(p: Path, raw: RawRecording, topic: str, key: str) -> list[dict[str, Any]]:
    """The last version of each object (events and hits are written again as they change)."""
    out: dict[Any, dict[str, Any]] = {}
    for t_ns, data in raw.messages.get(topic, []):
        obj = _json(p, topic, t_ns, data)
        if key not in obj:
            raise RecordingError(p, f"{topic}: message at log time {t_ns} ns has no {key!r}")
        out[obj[key]] = obj
    return [out[k] for k in sorted(out, key=lambda k: (str(type(k)), k))]
