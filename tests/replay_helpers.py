"""Test data for replay, bags and evaluate: a short simulator run with mallet hits, as a
`Recording` (flags from the batch detector) and as robot bags written with rosbags' writers.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from recordings.recording import RecordedJoint, Recording

#: control_msgs/msg/JointTrajectoryControllerState before 5.0 (`desired`) and from 5.0
#: (`reference`; 5.3 adds `speed_scaling_factor`).
JTCS_OLD = """std_msgs/Header header
string[] joint_names
trajectory_msgs/JointTrajectoryPoint desired
trajectory_msgs/JointTrajectoryPoint actual
trajectory_msgs/JointTrajectoryPoint error
"""
JTCS_NEW = """std_msgs/Header header
string[] joint_names
trajectory_msgs/JointTrajectoryPoint reference
trajectory_msgs/JointTrajectoryPoint feedback
trajectory_msgs/JointTrajectoryPoint error
trajectory_msgs/JointTrajectoryPoint output
float64 speed_scaling_factor
"""
JTCS = "control_msgs/msg/JointTrajectoryControllerState"
JS = "sensor_msgs/msg/JointState"


@dataclass(frozen=True)
class SimRun:
    t: np.ndarray  # (T,) s
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    q_des: np.ndarray
    qpos: np.ndarray
    names: tuple[str, ...]
    hits: tuple[dict, ...]


@functools.lru_cache(maxsize=4)
def sim_run(cycles: int = 500, seed: int = 3, hits: tuple = ((1.2, "r_arm_wr_p_link"),)) -> SimRun:
    """`cycles` control cycles of the idle simulator with hard mallet hits at (t, link)."""
    from app.sources import SimSource

    src = SimSource(seed=seed)
    sim = src.simulator
    for at, link in hits:
        sim.hit(link, intensity="hard", at=at)
    rows = [src.next_cycle() for _ in range(cycles)]
    stack = {k: np.array([getattr(c, k) for c in rows]) for k in ("t", "q", "qd", "tau", "q_des")}
    records = tuple(src.hit_records())
    return SimRun(
        qpos=np.array([c.qpos for c in rows]),
        names=tuple(j.name for j in src.joints),
        hits=records,
        **stack,
    )


def sim_recording(run: SimRun | None = None, settings: dict | None = None) -> Recording:
    """The run as a `Recording` of ours: recorded flags from `detector.detect` with
    `settings` (default: the simulator's calibration, as a live session runs)."""
    from detector import DetectorConfig, detect
    from sim.robot import detector_calibration, joint_by_name

    run = run or sim_run()
    cfg = DetectorConfig(**(settings or detector_calibration()))
    flags = detect(run.q, run.qd, run.tau, run.q_des, cfg).collision
    joints = []
    for n in run.names:
        j = joint_by_name(n)
        joints.append(RecordedJoint(j.id, j.name, j.link, j.servo, j.lower, j.upper, j.velocity))
    return Recording(
        path="sim-run.mcap",
        robot="THORMANG3",
        joints=tuple(joints),
        t=run.t,
        q=run.q,
        qd=run.qd,
        tau=run.tau,
        q_des=run.q_des,
        qpos=run.qpos,
        flags=flags,
        settings=cfg.to_dict(),
        hits=run.hits,
    )


def _stamp(store, t_ns: int):
    Time = store.types["builtin_interfaces/msg/Time"]
    return Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


def _header(store, t_ns: int, seq: int | None = None):
    Header = store.types["std_msgs/msg/Header"]
    if seq is None:
        return Header(stamp=_stamp(store, t_ns), frame_id="")
    return Header(seq=seq, stamp=_stamp(store, t_ns), frame_id="")


def joint_state(store, t_ns, names, pos, vel=(), eff=(), seq=None):
    JointState = store.types[JS]
    return JointState(
        header=_header(store, t_ns, seq),
        name=list(names),
        position=np.asarray(pos, dtype=float),
        velocity=np.asarray(vel, dtype=float),
        effort=np.asarray(eff, dtype=float),
    )


def _point(store, positions):
    P = store.types["trajectory_msgs/msg/JointTrajectoryPoint"]
    D = store.types["builtin_interfaces/msg/Duration"]
    e = np.zeros(0)
    return P(
        positions=np.asarray(positions, dtype=float),
        velocities=e,
        accelerations=e,
        effort=e,
        time_from_start=D(sec=0, nanosec=0),
    )


def ros2_store(layout: str | None = None):
    """The Humble typestore, plus JointTrajectoryControllerState in `layout` ("old"/"new")."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    if layout is not None:
        text = JTCS_OLD if layout == "old" else JTCS_NEW
        store.register(get_types_from_msg(text, JTCS))
    return store


def controller_state(store, layout: str, t_ns: int, names, desired):
    Msg = store.types[JTCS]
    zero = _point(store, np.zeros(len(names)))
    want = _point(store, desired)
    if layout == "old":
        return Msg(
            header=_header(store, t_ns),
            joint_names=list(names),
            desired=want,
            actual=zero,
            error=zero,
        )
    return Msg(
        header=_header(store, t_ns),
        joint_names=list(names),
        reference=want,
        feedback=zero,
        error=zero,
        output=zero,
        speed_scaling_factor=1.0,
    )


def write_ros2_bag(
    path: Path,
    run: SimRun,
    *,
    layout: str = "new",
    storage: str = "mcap",
    state_topic: str = "/joint_states",
    desired_topic: str = "/arm_controller/controller_state",
    effort: bool = True,
    mutate=None,
) -> Path:
    """The run as a ros2_control bag: JointState + JointTrajectoryControllerState (`layout`).
    `mutate(k, pos, vel, eff, t_ns) -> (pos, vel, eff, stamp_ns)` alters state message k
    (the header stamp; the bag's receive time stays `t_ns`)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = ros2_store(layout)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    names = list(run.names)
    with Writer(path, version=9, storage_plugin=plugin) as w:
        cs = w.add_connection(state_topic, JS, typestore=store)
        cd = w.add_connection(desired_topic, JTCS, typestore=store) if desired_topic else None
        for k in range(len(run.t)):
            t_ns = 1_700_000_000_000_000_000 + round(run.t[k] * 1e9)
            pos, vel, eff, stamp = run.q[k], run.qd[k], run.tau[k] if effort else (), t_ns
            if mutate is not None:  # may alter the header stamp; the bag's time stays
                pos, vel, eff, stamp = mutate(k, pos, vel, eff, t_ns)
            msg = joint_state(store, stamp, names, pos, vel, eff)
            w.write(cs, t_ns, store.serialize_cdr(msg, JS))
            if cd is not None:
                cmsg = controller_state(store, layout, t_ns, names, run.q_des[k])
                w.write(cd, t_ns, store.serialize_cdr(cmsg, JTCS))
    return path


def write_robotis_bag(path: Path, run: SimRun, *, goal_every: int = 1) -> Path:
    """The run as a ROBOTIS ROS 1 bag: /robotis/present_joint_states (position, velocity,
    effort) and /robotis/goal_joint_states (positions only, every `goal_every` cycles),
    names in a framework order that is not ID order."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    order = np.argsort([n[::-1] for n in run.names])  # some order that is not ID order
    names = [run.names[i] for i in order]
    with Writer(path) as w:
        cs = w.add_connection("/robotis/present_joint_states", JS, typestore=store)
        cg = w.add_connection("/robotis/goal_joint_states", JS, typestore=store)
        for k in range(len(run.t)):
            t_ns = 1_600_000_000_000_000_000 + round(run.t[k] * 1e9)
            if k % goal_every == 0:
                goal = joint_state(store, t_ns - 1000, names, run.q_des[k, order], seq=k)
                w.write(cg, t_ns - 1000, store.serialize_ros1(goal, JS))
            msg = joint_state(
                store, t_ns, names, run.q[k, order], run.qd[k, order], run.tau[k, order], seq=k
            )
            w.write(cs, t_ns, store.serialize_ros1(msg, JS))
    return path
