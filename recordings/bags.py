"""Robot bags into a `Recording`: ROS 1 `.bag`, ROS 2 `.db3` and `.mcap` (bag directories too).

Read with `rosbags` (no ROS install), always decoding with the message
definitions stored in the bag (a bag without any falls back to the distro's
typestore: ROS 1 Noetic, ROS 2 Humble).

    rec = read_bag("trial.bag")                       # topics detected
    rec = read_bag("run_0.mcap", BagConfig(desired_topic="/arm_controller/controller_state"))

Measured state: a `sensor_msgs/msg/JointState` topic (`/robotis/present_joint_states`
on ROBOTIS robots, `/joint_states` under ros2_control). Desired positions: a second
`JointState` topic (`/robotis/goal_joint_states`, `/joint_commands`; positions
only is fine) or `control_msgs/msg/JointTrajectoryControllerState` (`reference`
since 5.0, `desired` before). The state stream defines the cycles; the desired
position of each cycle is the latest one at or before its stamp. Every fallback
is listed in `Recording.notes` and in docs/spec/interfaces.md ("Robot bags").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import RecordingError
from .recording import RecordedJoint, Recording

__all__ = [
    "CONTROLLER_STATE",
    "DESIRED_TOPICS",
    "JOINT_STATE",
    "STATE_TOPICS",
    "BagConfig",
    "is_bag",
    "read_bag",
]

JOINT_STATE = "sensor_msgs/msg/JointState"
CONTROLLER_STATE = "control_msgs/msg/JointTrajectoryControllerState"
#: Topics tried, in order, when none is given.
STATE_TOPICS = ("/robotis/present_joint_states", "/joint_states")
DESIRED_TOPICS = ("/robotis/goal_joint_states", "/joint_commands")

#: progress(messages read, messages to read)
Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class BagConfig:
    """Which topics carry the measured state and the desired positions (None: detect)."""

    state_topic: str | None = None
    desired_topic: str | None = None


def is_bag(path: str | Path) -> bool:
    """True for what `read_bag` takes by its name: a ROS 1 `.bag`, a ROS 2 `.db3`, or a
    ROS 2 bag directory (with `metadata.yaml`). An `.mcap` may be either ours or a bag."""
    p = Path(path)
    return p.suffix in (".bag", ".db3") or (p.is_dir() and (p / "metadata.yaml").exists())


@dataclass
class _Stream:
    """Decoded messages of one topic (lists, one entry per message)."""

    topic: str
    msgtype: str
    stamps: list[int]
    log_times: list[int]
    names: list[tuple[str, ...]]
    position: list[np.ndarray]
    velocity: list[np.ndarray]
    effort: list[np.ndarray]


def read_bag(
    path: str | Path, cfg: BagConfig | None = None, progress: Progress | None = None
) -> Recording:
    """Read a robot bag; `RecordingError` naming the file and the problem when it cannot be
    used (missing topic, no effort, no desired position for a joint, too few samples)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    cfg = cfg or BagConfig()
    path = Path(path)
    if not path.exists():
        raise RecordingError(path, "no such file or directory")
    ros1 = path.suffix == ".bag"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    try:
        with AnyReader([path], default_typestore=store) as reader:
            topics = {name: info.msgtype or "" for name, info in reader.topics.items()}
            state_topic = _state_topic(path, topics, cfg.state_topic)
            desired_topic = _desired_topic(path, topics, cfg.desired_topic, state_topic)
            state, desired = _read(reader, path, topics, state_topic, desired_topic, progress)
    except RecordingError:
        raise
    except Exception as e:  # rosbags' reader, typesys and serde errors, sqlite, I/O
        raise RecordingError(path, f"not a readable robot bag ({type(e).__name__}: {e})") from None
    meta = {
        "source": "ros1" if ros1 else "ros2",
        "topics": {"state": state_topic, "desired": desired_topic},
        "types": {"state": topics[state_topic], "desired": topics[desired_topic]},
    }
    return _assemble(path, state, desired, meta)


# -- topics ------------------------------------------------------------------------------------


def _listing(topics: dict[str, str]) -> str:
    return ", ".join(f"{t} ({m})" for t, m in sorted(topics.items())) or "none"


def _state_topic(path: Path, topics: dict[str, str], given: str | None) -> str:
    if given is not None:
        if given not in topics:
            raise RecordingError(
                path, f"state topic {given} not in the bag; topics: {_listing(topics)}"
            )
        if topics[given] != JOINT_STATE:
            raise RecordingError(path, f"state topic {given} is {topics[given]}, not {JOINT_STATE}")
        return given
    for name in STATE_TOPICS:
        if topics.get(name) == JOINT_STATE:
            return name
    states = [t for t, m in topics.items() if m == JOINT_STATE and t not in DESIRED_TOPICS]
    if len(states) == 1:
        return states[0]
    problem = (
        f"no measured joint state: none of {', '.join(STATE_TOPICS)}"
        if not states
        else f"several {JOINT_STATE} topics ({', '.join(sorted(states))})"
    )
    raise RecordingError(path, f"{problem}; name it with --state-topic. Topics: {_listing(topics)}")


def _desired_topic(path: Path, topics: dict[str, str], given: str | None, state: str) -> str:
    kinds = (JOINT_STATE, CONTROLLER_STATE)
    if given is not None:
        if given not in topics:
            raise RecordingError(
                path, f"desired topic {given} not in the bag; topics: {_listing(topics)}"
            )
        if given == state:
            raise RecordingError(path, f"desired topic {given} is the state topic")
        if topics[given] not in kinds:
            raise RecordingError(
                path, f"desired topic {given} is {topics[given]}, not one of {', '.join(kinds)}"
            )
        return given
    for name in DESIRED_TOPICS:
        if topics.get(name) == JOINT_STATE and name != state:
            return name
    controllers = sorted(t for t, m in topics.items() if m == CONTROLLER_STATE)
    if len(controllers) == 1:
        return controllers[0]
    problem = (
        f"several {CONTROLLER_STATE} topics ({', '.join(controllers)})"
        if controllers
        else f"no desired positions: none of {', '.join(DESIRED_TOPICS)} and no {CONTROLLER_STATE}"
    )
    raise RecordingError(
        path,
        f"{problem}; the detector's condition 2 (tracking error) needs the desired positions: "
        f"name the topic with --desired-topic. Topics: {_listing(topics)}",
    )


# -- messages ----------------------------------------------------------------------------------


def _floats(values: Any) -> np.ndarray:
    return np.asarray(values, dtype=float).reshape(-1)


def _read(
    reader: Any,
    path: Path,
    topics: dict[str, str],
    state_topic: str,
    desired_topic: str,
    progress: Progress | None,
) -> tuple[_Stream, _Stream]:
    streams = {
        t: _Stream(t, topics[t], [], [], [], [], [], []) for t in (state_topic, desired_topic)
    }
    conns = [c for c in reader.connections if c.topic in streams]
    total = sum(c.msgcount for c in conns)
    for count, (conn, log_time, raw) in enumerate(reader.messages(connections=conns), 1):
        s = streams[conn.topic]
        msg = reader.deserialize(raw, conn.msgtype)
        stamp = msg.header.stamp
        s.stamps.append(int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec))
        s.log_times.append(int(log_time))
        if conn.msgtype == JOINT_STATE:
            names, point = tuple(msg.name), msg
            pos, vel, eff = point.position, point.velocity, point.effort
        else:
            names, point = tuple(msg.joint_names), _controller_point(msg)
            if point is None:
                raise RecordingError(
                    path,
                    f"{conn.topic} message {len(s.stamps)}: {conn.msgtype} has neither "
                    "'reference' nor 'desired' positions",
                )
            pos, vel, eff = point.positions, (), ()
        s.names.append(names)
        s.position.append(_floats(pos))
        s.velocity.append(_floats(vel))
        s.effort.append(_floats(eff))
        _check_lengths(path, s, names)
        if progress is not None and count % 2048 == 0:
            progress(count, total)
    if progress is not None:
        progress(total, total)
    return streams[state_topic], streams[desired_topic]


def _controller_point(msg: Any) -> Any:
    """Desired = `reference` (control_msgs 4.4+), else `desired` (before 5.0)."""
    for name in ("reference", "desired"):
        point = getattr(msg, name, None)
        if point is not None and len(point.positions):
            return point
    return None


def _check_lengths(path: Path, s: _Stream, names: tuple[str, ...]) -> None:
    k = len(s.stamps)
    for field, values in (("position", s.position), ("velocity", s.velocity), ("effort", s.effort)):
        n = len(values[-1])
        if n and n != len(names):
            raise RecordingError(
                path, f"{s.topic} message {k}: {field} has {n} entries for {len(names)} joint names"
            )
    if not len(s.position[-1]) and names:
        raise RecordingError(path, f"{s.topic} message {k}: no positions")


# -- assembling the recording ------------------------------------------------------------------


def _times(s: _Stream, notes: list[str]) -> np.ndarray:
    stamps = np.asarray(s.stamps, dtype=np.int64)
    if len(stamps) and (stamps == 0).any():
        notes.append(f"{s.topic}: header stamps missing (zero): the bag's receive times are used")
        return np.asarray(s.log_times, dtype=np.int64)
    return stamps


def _order(t: np.ndarray, topic: str, notes: list[str], keep: str) -> np.ndarray:
    """Indices that sort `t` (ns) and drop duplicate stamps (keeping the `keep` one)."""
    order = np.argsort(t, kind="stable")
    back = int((np.diff(t) < 0).sum())
    if back:
        notes.append(f"{topic}: {back} message(s) out of stamp order: sorted by stamp")
    ts = t[order]
    dup = np.diff(ts) == 0
    if dup.any():
        mask = np.r_[True, ~dup] if keep == "first" else np.r_[~dup, True]
        notes.append(f"{topic}: {int(dup.sum())} duplicate stamp(s): the {keep} message kept")
        order = order[mask]
    return order


def _matrix(
    s: _Stream, field: str, rows: np.ndarray, cols: dict[str, int], n: int
) -> tuple[np.ndarray, np.ndarray]:
    """(len(rows), n) values of `field` by joint name, and where a message gave one (bool)."""
    out = np.full((len(rows), n), np.nan)
    given = np.zeros((len(rows), n), dtype=bool)
    values: list[np.ndarray] = getattr(s, field)
    groups: dict[tuple[str, ...], list[int]] = {}  # messages naming the same joints, in order
    for i, k in enumerate(rows.tolist()):
        if len(values[k]):
            groups.setdefault(s.names[k], []).append(i)
    for names, idx in groups.items():
        pairs = [(cols[x], j) for j, x in enumerate(names) if x in cols]
        if not pairs:
            continue
        c, j = (list(v) for v in zip(*pairs))
        block = np.stack([values[k] for k in rows[idx].tolist()])  # (messages, len(names))
        out[np.ix_(idx, c)] = block[:, j]
        given[np.ix_(idx, c)] = True
    return out, given


def _columns(path: Path, state: _Stream, rows: np.ndarray) -> tuple[list[str], str, list[str]]:
    """Joint names in column order, the robot, and notes. THORMANG3 (at least half of the
    names are its joints): its joints in ID order, other names dropped; else the bag's order."""
    from sim.robot import JOINTS

    distinct = dict.fromkeys(state.names[k] for k in rows.tolist())  # usually one tuple
    names = list(dict.fromkeys(x for group in distinct for x in group))
    if not names:
        raise RecordingError(path, f"{state.topic}: the messages name no joints")
    ids = {j.name: j.id for j in JOINTS}
    known = [x for x in names if x in ids]
    if len(known) * 2 >= len(names):
        dropped = [x for x in names if x not in ids]
        notes = [f"not THORMANG3 joints, not monitored: {', '.join(dropped)}"] if dropped else []
        return sorted(known, key=ids.__getitem__), "THORMANG3", notes
    return names, "unknown", []


def _joints(names: Sequence[str], robot: str) -> tuple[RecordedJoint, ...]:
    if robot != "THORMANG3":
        return tuple(RecordedJoint(id=i + 1, name=x) for i, x in enumerate(names))
    from sim.robot import joint_by_name

    out = []
    for x in names:
        j = joint_by_name(x)
        out.append(RecordedJoint(j.id, j.name, j.link, j.servo, j.lower, j.upper, j.velocity))
    return tuple(out)


def _assemble(path: Path, state: _Stream, desired: _Stream, meta: dict[str, Any]) -> Recording:
    notes: list[str] = []
    if len(state.stamps) < 2:
        raise RecordingError(path, f"{state.topic}: {len(state.stamps)} message(s), need >= 2")
    if not desired.stamps:
        raise RecordingError(path, f"{desired.topic}: no messages (no desired positions)")
    ts_ns = _times(state, notes)
    rows = _order(ts_ns, state.topic, notes, keep="first")
    ts_ns = ts_ns[rows]
    names, robot, more = _columns(path, state, rows)
    notes += more
    cols = {x: i for i, x in enumerate(names)}
    n = len(names)
    q, has_q = _matrix(state, "position", rows, cols, n)
    tau, has_tau = _matrix(state, "effort", rows, cols, n)
    qd, has_qd = _matrix(state, "velocity", rows, cols, n)
    if not has_q.all():
        notes.append(
            f"{state.topic}: {int((~has_q).sum())} joint sample(s) missing from their "
            "message: those joint-cycles are faults (no flag)"
        )
    no_effort = ~has_tau.any(axis=1)
    if no_effort.all():
        raise RecordingError(
            path,
            f"{state.topic} carries no effort (torque): the detector's condition 3 (torque slope) "
            "needs it",
        )
    if no_effort.any():
        notes.append(
            f"{state.topic}: {int(no_effort.sum())} message(s) without effort: "
            "those cycles are faults (no flag)"
        )

    # Desired: sorted, the latest message of a stamp wins, each joint's last value held on.
    td_ns = _times(desired, notes)
    drows = _order(td_ns, desired.topic, notes, keep="last")
    td_ns = td_ns[drows]
    extra = sorted({x for k in drows for x in desired.names[k]} - set(cols))
    if extra:
        notes.append(f"{desired.topic}: joints not in the state ignored: {', '.join(extra)}")
    qdes_msgs, named = _matrix(desired, "position", drows, cols, n)
    never = [names[c] for c in np.flatnonzero(~named.any(axis=0))]
    if never:
        raise RecordingError(
            path,
            f"{desired.topic} gives no desired position for {', '.join(never)} (condition 2, the "
            "tracking error, needs one for every monitored joint)",
        )
    qdes_msgs = _ffill(qdes_msgs, named)
    # The first message at which every joint has had a desired position.
    ready = int(np.flatnonzero(np.logical_or.accumulate(named, axis=0).all(axis=1))[0])
    at = np.searchsorted(td_ns, ts_ns, side="right") - 1
    usable = at >= ready
    lead = int((~usable).sum())
    if not usable.any():
        raise RecordingError(path, f"every {state.topic} sample precedes the desired positions")
    if lead:
        notes.append(f"{lead} state sample(s) before the first desired position dropped")
    keep = np.flatnonzero(usable)
    if len(keep) < 2:
        raise RecordingError(path, "fewer than 2 state samples with a desired position")
    ts_ns, q, qd, tau = ts_ns[keep], q[keep], qd[keep], tau[keep]
    q_des = qdes_msgs[at[keep]]

    t = (ts_ns - ts_ns[0]) / 1e9
    no_vel = ~has_qd[keep].any(axis=1)
    if no_vel.any():
        grad = np.gradient(q, t, axis=0)
        qd[no_vel] = grad[no_vel]
        notes.append(
            f"{state.topic}: velocity missing in {int(no_vel.sum())} message(s): "
            "taken as the position's finite difference over the stamps"
        )
    bad = sum(int((~np.isfinite(a)).sum()) for a in (q, qd, tau, q_des))
    if bad:
        notes.append(
            f"{bad} non-finite value(s): the detector marks those joint-cycles as faults (no flag)"
        )
    meta = {**meta, "t0_ns": int(ts_ns[0]), "joint_names": list(names)}
    return Recording(
        path=str(path),
        robot=robot,
        joints=_joints(names, robot),
        t=t,
        q=q,
        qd=qd,
        tau=tau,
        q_des=q_des,
        metadata=meta,
        notes=tuple(notes),
    )


def _ffill(a: np.ndarray, given: np.ndarray) -> np.ndarray:
    """Each column's last given value held on down the rows where none was given."""
    idx = np.where(given, np.arange(len(a))[:, None], 0)
    np.maximum.accumulate(idx, axis=0, out=idx)
    out = a[idx, np.arange(a.shape[1])]
    return out
