"""Robot bags written in the test with rosbags' own writers (ROS 2 MCAP and db3 with both
JointTrajectoryControllerState layouts, ROS 1 with ROBOTIS topic names), read into a
`Recording`, replayed through a real Session and evaluated; bad bags give clear errors."""

from __future__ import annotations

import numpy as np
import pytest
from polling import wait_for
from replay_helpers import (
    JS,
    joint_state,
    ros2_store,
    sim_run,
    write_robotis_bag,
    write_ros2_bag,
)

from app.evaluate import evaluate_recording
from app.session import Session
from app.settings import AppSettings
from detector import DetectorConfig, detect
from recordings.bags import BagConfig, read_bag
from recordings.errors import RecordingError
from recordings.loader import read_any
from recordings.recording import RecordedJoint, Recording
from recordings.replay import ReplaySource

HIT = (1.2, "r_arm_wr_p_link")
RIGHT_ARM = {1, 3, 5, 7, 9, 11, 13}


@pytest.fixture(scope="module")
def run():
    return sim_run(cycles=400, hits=(HIT,))


@pytest.fixture(scope="module")
def bags(run, tmp_path_factory):
    d = tmp_path_factory.mktemp("bags")
    new = write_ros2_bag(d / "ros2_new", run, layout="new", storage="mcap")
    old = write_ros2_bag(d / "ros2_old", run, layout="old", storage="sqlite")
    return {
        "ros2 mcap, reference (5.0+)": next(new.glob("*.mcap")),  # the .mcap file alone
        "ros2 db3, desired (< 5.0)": old,  # the bag directory
        "ros1 ROBOTIS": write_robotis_bag(d / "robotis.bag", run, goal_every=3),
    }


KINDS = ["ros2 mcap, reference (5.0+)", "ros2 db3, desired (< 5.0)", "ros1 ROBOTIS"]


@pytest.mark.parametrize("kind", KINDS)
def test_a_bag_reads_back_the_signals_in_thormang3_id_order(bags, run, kind):
    rec = read_any(bags[kind])
    assert rec.robot == "THORMANG3" and rec.joint_ids == list(range(1, 30))
    assert [j.name for j in rec.joints] == list(run.names)
    assert rec.n_cycles == len(run.t) and rec.flags is None and rec.settings == {}
    np.testing.assert_allclose(rec.t, run.t - run.t[0], atol=1e-9)
    for name in ("q", "qd", "tau"):
        np.testing.assert_array_equal(getattr(rec, name), getattr(run, name))
    if kind == "ros1 ROBOTIS":
        # Goals every third cycle: each cycle takes the latest goal at or before it.
        latest = (np.arange(len(run.t)) // 3) * 3
        np.testing.assert_array_equal(rec.q_des, run.q_des[latest])
        assert rec.metadata["topics"] == {
            "state": "/robotis/present_joint_states",
            "desired": "/robotis/goal_joint_states",
        }
    else:
        np.testing.assert_array_equal(rec.q_des, run.q_des)
        assert rec.metadata["topics"]["desired"] == "/arm_controller/controller_state"


@pytest.mark.parametrize("kind", KINDS)
def test_a_bag_replays_through_the_session_and_evaluates(bags, run, kind):
    rec = read_any(bags[kind])
    flags = []

    class Sink:
        def on_cycle(self, c):
            flags.append(c.out.collision.copy())

        def close(self):
            pass

    with Session(
        AppSettings(fast=True, policy="monitor"), source=ReplaySource(rec), sinks=[Sink()]
    ) as s:
        wait_for(lambda: s.health()["source_ended"], timeout=60, what="the end of the bag")
        assert s.config()["window"] == DetectorConfig().window  # a bag: the paper's preset
        assert s.robot()["name"] == "THORMANG3"
    batch = detect(rec.q, rec.qd, rec.tau, rec.q_des, DetectorConfig(dt=rec.dt)).collision
    assert np.array_equal(np.array(flags), batch)

    report = evaluate_recording(rec)
    t_hit = run.hits[0]["t_contact"] - run.t[0]  # the bag's clock starts at its first sample
    near = [e for e in report["events"] if abs(e["t_start"] - t_hit) < 0.1]
    assert near, report["events"]
    flagged = {j["id"] for j in near[0]["joints"]}
    assert flagged & RIGHT_ARM
    assert all(j["name"] for j in near[0]["joints"])
    assert report["score"] is None  # a bag holds no ground truth


def test_topics_can_be_given(bags, run, tmp_path):
    p = write_ros2_bag(
        tmp_path / "named", run, state_topic="/robot/state", desired_topic="/robot/jtc_state"
    )
    # The only JointState topic and the only controller state are taken as they are ...
    rec = read_bag(p)
    assert rec.metadata["topics"] == {"state": "/robot/state", "desired": "/robot/jtc_state"}
    # ... and named topics must exist and have a usable type.
    with pytest.raises(RecordingError, match="/nope not in the bag"):
        read_bag(p, BagConfig(state_topic="/nope"))
    with pytest.raises(RecordingError, match="is the state topic"):
        read_bag(p, BagConfig(state_topic="/robot/state", desired_topic="/robot/state"))


# -- bad bags ----------------------------------------------------------------------------------


def test_no_desired_positions_is_refused_naming_condition_2(run, tmp_path):
    p = write_ros2_bag(tmp_path / "nodes", run, desired_topic=None)
    with pytest.raises(RecordingError, match="condition 2") as e:
        read_bag(p)
    assert "--desired-topic" in str(e.value) and str(p) in str(e.value)


def test_no_effort_is_refused_naming_condition_3(run, tmp_path):
    p = write_ros2_bag(tmp_path / "noeff", run, effort=False)
    with pytest.raises(RecordingError, match=r"effort.*condition 3"):
        read_bag(p)


def test_nan_samples_become_faults_not_a_crash(run, tmp_path):
    def nan(k, pos, vel, eff, t_ns):
        if k in (200, 201):
            pos = pos.copy()
            pos[12] = np.nan
        return pos, vel, eff, t_ns

    rec = read_bag(write_ros2_bag(tmp_path / "nan", run, mutate=nan))
    assert np.isnan(rec.q[200:202, 12]).all()
    assert any("non-finite" in n for n in rec.notes)
    series = detect(rec.q, rec.qd, rec.tau, rec.q_des, DetectorConfig(dt=rec.dt))
    assert series.fault[200, 12] and not series.collision[200, 12]
    assert evaluate_recording(rec)["cycles"] == rec.n_cycles


def test_duplicate_and_out_of_order_stamps_are_mended_and_noted(run, tmp_path):
    def stamps(k, pos, vel, eff, t_ns):
        if k == 100:
            t_ns -= 8_000_000  # the same stamp as message 99
        if k == 300:
            t_ns -= 12_000_000  # between messages 298 and 299
        return pos, vel, eff, t_ns

    rec = read_bag(write_ros2_bag(tmp_path / "stamps", run, mutate=stamps))
    assert rec.n_cycles == len(run.t) - 1
    assert np.all(np.diff(rec.t) > 0)
    assert any("duplicate stamp" in n for n in rec.notes)
    assert any("out of stamp order" in n for n in rec.notes)
    np.testing.assert_array_equal(rec.q[99], run.q[99])  # the first of the duplicates kept


def test_a_robot_that_is_not_ours_runs_with_column_ids(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = ros2_store()
    names = ["shoulder", "elbow", "wrist"]
    rng = np.random.default_rng(0)
    with Writer(tmp_path / "other", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cs = w.add_connection("/joint_states", JS, typestore=store)
        cd = w.add_connection("/joint_commands", JS, typestore=store)
        for k in range(100):
            t = 10**18 + k * 4_000_000  # 250 Hz
            q = 0.1 * np.sin(k / 20 + np.arange(3)) + 1e-4 * rng.standard_normal(3)
            msg = joint_state(store, t, names, q, np.zeros(3), rng.standard_normal(3))
            w.write(cs, t, store.serialize_cdr(msg, JS))
            w.write(cd, t, store.serialize_cdr(joint_state(store, t, names, q), JS))
    rec = read_any(next((tmp_path / "other").glob("*.mcap")))
    assert rec.robot == "unknown" and rec.joint_ids == [1, 2, 3]
    assert [j.name for j in rec.joints] == names
    assert rec.dt == pytest.approx(0.004)
    assert evaluate_recording(rec)["dt"] == pytest.approx(0.004)


def test_joints_the_desired_topic_never_names_are_refused(run, tmp_path):
    from rosbags.rosbag2 import Writer

    store = ros2_store()
    names = list(run.names)
    with Writer(tmp_path / "partial", version=9) as w:
        cs = w.add_connection("/joint_states", JS, typestore=store)
        cd = w.add_connection("/joint_commands", JS, typestore=store)
        for k in range(50):
            t = 10**18 + k * 8_000_000
            msg = joint_state(store, t, names, run.q[k], run.qd[k], run.tau[k])
            w.write(cs, t, store.serialize_cdr(msg, JS))
            goal = joint_state(store, t, [*names[:-1], "gripper"], run.q_des[k])
            w.write(cd, t, store.serialize_cdr(goal, JS))
    with pytest.raises(RecordingError, match="no desired position for head_p"):
        read_bag(tmp_path / "partial")


def test_thormang3_bags_drop_joints_that_are_not_monitored(run, tmp_path):
    from rosbags.rosbag2 import Writer

    store = ros2_store()
    names = [*run.names, "r_arm_grip"]
    with Writer(tmp_path / "grip", version=9) as w:
        cs = w.add_connection("/joint_states", JS, typestore=store)
        cd = w.add_connection("/joint_commands", JS, typestore=store)
        for k in range(50):
            t = 10**18 + k * 8_000_000
            extra = lambda a: np.r_[a, 0.0]  # noqa: E731
            msg = joint_state(store, t, names, extra(run.q[k]), extra(run.qd[k]), extra(run.tau[k]))
            w.write(cs, t, store.serialize_cdr(msg, JS))
            w.write(
                cd, t, store.serialize_cdr(joint_state(store, t, names, extra(run.q_des[k])), JS)
            )
    rec = read_bag(tmp_path / "grip")
    assert len(rec.joints) == 29 and any("r_arm_grip" in n for n in rec.notes)


@pytest.mark.parametrize("name", ["garbage.bag", "garbage.mcap", "garbage.db3"])
def test_a_file_that_is_not_a_bag_gives_a_clear_error(tmp_path, name):
    p = tmp_path / name
    p.write_bytes(b"this is not a bag at all" * 10)
    with pytest.raises(RecordingError) as e:
        read_any(p)
    assert str(p) in str(e.value)


def test_a_missing_file_is_named(tmp_path):
    with pytest.raises(RecordingError, match="no such file"):
        read_any(tmp_path / "absent.bag")


def test_another_robot_drawn_with_its_own_model(tmp_path):
    from recordings.loader import load_model

    xml = tmp_path / "arm.xml"
    xml.write_text(
        "<mujoco><worldbody><body name='upper'><joint name='shoulder' axis='0 1 0'/>"
        "<geom size='0.05 0.2' type='capsule'/><body name='fore' pos='0 0 -0.4'>"
        "<joint name='elbow' axis='0 1 0'/><geom size='0.04 0.2' type='capsule'/>"
        "</body></body></worldbody></mujoco>"
    )
    joints = tuple(RecordedJoint(i + 1, n) for i, n in enumerate(["shoulder", "elbow", "x"]))
    t = np.arange(4) * 0.01
    q = np.tile([0.1, 0.2, 0.3], (4, 1))
    rec = Recording("r", "unknown", joints, t, q, q, q, q)
    assert load_model(rec) is None  # not ours, no model given: no 3D view
    model = load_model(rec, xml)
    src = ReplaySource(rec, model=model)
    assert src.links == ()
    np.testing.assert_array_equal(src.next_cycle().qpos, [0.1, 0.2])  # by joint name
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(ValueError, match=r"broken\.xml"):
        load_model(rec, broken)
