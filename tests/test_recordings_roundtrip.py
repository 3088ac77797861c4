"""A real recorded session (Session + SimSource + the recorder) read back two ways: with the
independent `mcap` reader and `mcap_ros2`'s decoder (every message, names, values), and with
our `read_recording`. The cycles the loop published are kept by a second sink as the truth."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from polling import wait_for

from app.session import Session
from app.settings import AppSettings
from recordings import read_recording
from recordings import schemas as S
from recordings.foxglove import STATE_COLOURS, descriptor_set

WRIST = "r_arm_wr_p_link"


class Keep:
    """A sink that keeps every cycle (the loop's own objects) and every operator action."""

    def __init__(self) -> None:
        self.cycles: list = []
        self.actions: list = []

    def on_cycle(self, c) -> None:
        self.cycles.append(c)

    def on_operator(self, a) -> None:
        self.actions.append(a)

    def close(self) -> None:
        pass


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    keep = Keep()
    s = Session(AppSettings(fast=True, headless=True, seed=2, record_dir=d), sinks=[keep])
    with s:
        wait_for(lambda: s.t > 0.3)
        status = s.start_recording(sender="test:start")
        assert status["active"] and status["file"].endswith(".mcap")
        t0 = s.t
        s.hit(WRIST, intensity="hard", sender="test:hit")
        s.set_config({"window": 24}, sender="test:config")
        wait_for(lambda: s.t > t0 + 2.5, what="2.5 s of session time")
        done = s.stop_recording(sender="test:stop")
        session_hits, session_events = s.hits(), s.events()
    assert not done["active"] and done["complete"] and done["error"] is None
    assert done["dropped"] == 0
    path = d / done["file"]
    return path, keep, session_hits, session_events, done


def _topic_messages(path):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        out: dict[str, list] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((schema, channel, message))
        summary = reader.get_summary()
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = {a.name: a for a in reader.iter_attachments()}
    return out, summary, meta, attachments


def _recorded_cycles(keep: Keep, stamps_ns: list[int]) -> list:
    by_ns = {round(c.t * 1e9): c for c in keep.cycles}
    return [by_ns[t] for t in stamps_ns]


def test_every_ros2_message_decodes_with_mcap_ros2(recorded):
    path, keep, *_ = recorded
    topics, summary, _, _ = _topic_messages(path)
    assert summary is not None and summary.statistics.message_count > 0
    states, cmds, det = topics[S.TOPIC_STATES], topics[S.TOPIC_COMMANDS], topics[S.TOPIC_DETECTOR]
    assert len(states) == len(cmds) == len(det) > 2.5 / 0.008 - 5
    decode = DecoderFactory()
    stamps = []
    for schema, channel, m in states:
        assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
        assert schema.name == "sensor_msgs/msg/JointState"
        msg = decode.decoder_for("cdr", schema)(m.data)
        t_ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        assert t_ns == m.log_time
        stamps.append(t_ns)
    cycles = _recorded_cycles(keep, stamps)
    assert [c.index for c in cycles] == list(range(cycles[0].index, cycles[0].index + len(cycles)))
    names = [j.name for j in cycles[0].joints]
    state_dec = decode.decoder_for("cdr", states[0][0])
    det_dec = decode.decoder_for("cdr", det[0][0])
    for c, (_, _, ms), (_, _, mc), (_, _, md) in zip(cycles, states, cmds, det):
        js = state_dec(ms.data)
        assert js.name == names
        np.testing.assert_array_equal(js.position, c.sample.q)
        np.testing.assert_array_equal(js.velocity, c.sample.qd)
        np.testing.assert_array_equal(js.effort, c.sample.tau)
        jc = state_dec(mc.data)
        assert jc.name == names and jc.velocity == [] and jc.effort == []
        np.testing.assert_array_equal(jc.position, c.sample.q_des)
        d = det_dec(md.data)
        o = c.out
        assert d.ready == bool(o.ready) and d.name == names
        assert list(d.id) == [j.id for j in c.joints]
        v = np.column_stack([d.position_change, d.tracking_error, d.torque_slope])
        th = np.column_stack([d.mam, d.dp_max, d.s_max])
        cond = np.column_stack([d.position_condition, d.tracking_condition, d.torque_condition])
        np.testing.assert_array_equal(v, o.values)
        np.testing.assert_array_equal(th, o.thresholds)
        np.testing.assert_array_equal(cond, o.conditions)
        np.testing.assert_array_equal(d.collision, o.collision)
        np.testing.assert_array_equal(d.fault, o.fault)
        np.testing.assert_array_equal(d.planned, c.planned)
        np.testing.assert_array_equal(d.filtered_torque, o.filtered_torque)
        np.testing.assert_array_equal(d.residual, o.residual)
        np.testing.assert_array_equal(d.residual_flag, o.residual_flag)
        np.testing.assert_array_equal(d.residual_limit, o.residual_limit)
    assert any(any(det_dec(m.data).collision) for _, _, m in det), "the hit raised no flag"
    # The default (simulator) setting runs the residual: it is recorded, limit and all.
    assert any(any(det_dec(m.data).residual_flag) for _, _, m in det)
    assert all(min(det_dec(m.data).residual_limit) > 0 for _, _, m in det[-10:])


def test_json_topics_metadata_and_model(recorded):
    path, keep, hits, events, _ = recorded
    topics, _, meta, attachments = _topic_messages(path)
    for topic in (S.TOPIC_EVENTS, S.TOPIC_HITS, S.TOPIC_OPERATOR):
        schema, channel, _ = topics[topic][0]
        assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
        assert json.loads(schema.data)["type"] == "object"
        for _, _, m in topics[topic]:
            assert isinstance(json.loads(m.data), dict)
            assert b"NaN" not in m.data and b"Infinity" not in m.data
    ops = [json.loads(m.data) for _, _, m in topics[S.TOPIC_OPERATOR]]
    assert [(o["kind"], o["sender"]) for o in ops] == [
        ("recording", "test:start"),
        ("hit", "test:hit"),
        ("config", "test:config"),
        ("recording", "test:stop"),
    ]
    assert ops[2]["ok"] and ops[2]["result"]["window"] == 24
    last_hit = json.loads(topics[S.TOPIC_HITS][-1][2].data)
    assert last_hit == hits[-1] and last_hit["link"] == WRIST
    recorded_events = {}
    for _, _, m in topics[S.TOPIC_EVENTS]:
        e = json.loads(m.data)
        recorded_events[e["event_id"]] = e
    # Every event of the recording's span is in it, in its final form once settled.
    t_first = keep_t0 = json.loads(topics[S.TOPIC_OPERATOR][0][2].data)["t"]
    during = [e for e in events if e["t_start"] >= keep_t0]
    assert recorded_events and sorted(recorded_events) == [e["event_id"] for e in during]
    t_stop = json.loads(topics[S.TOPIC_OPERATOR][-1][2].data)["t"]
    settled = [e for e in during if e["t_end"] is not None and e["t_end"] < t_stop - 1.5]
    assert all(recorded_events[e["event_id"]] == e for e in settled) and t_first > 0

    m = meta[S.METADATA_SESSION]
    joints = keep.cycles[0].joints
    assert m["robot"] == "THORMANG3" and m["format_version"] == "1"
    assert json.loads(m["joint_names"]) == [j.name for j in joints]
    assert json.loads(m["joint_ids"]) == [j.id for j in joints]
    settings = json.loads(m["detector"])
    assert settings["window"] == 20 and settings["floor"][0] > 0  # the calibration in force
    assert {"policy", "hold_time", "dt", "hampel_window"} <= set(settings)
    assert float(m["control_dt"]) == 0.008 and m["version"]
    model = mujoco.MjModel.from_xml_string(attachments[S.ATTACHMENT_MODEL].data.decode())
    assert model.nq == len(keep.cycles[0].sample.qpos) and model.nbody > 30


def test_foxglove_topics_use_the_published_schemas(recorded):
    path, *_ = recorded
    topics, *_ = _topic_messages(path)
    for topic, cls in ((S.TOPIC_TF, FrameTransforms), (S.TOPIC_SCENE, SceneUpdate)):
        schema, channel, _ = topics[topic][0]
        assert channel.message_encoding == "protobuf" and schema.encoding == "protobuf"
        assert schema.name == cls.DESCRIPTOR.full_name
        assert schema.data == descriptor_set(cls)
    n_cycles = len(topics[S.TOPIC_STATES])
    n_tf = len(topics[S.TOPIC_TF])
    assert n_cycles / 5 < n_tf < n_cycles / 3  # decimated to about 30 Hz of 125 Hz
    tf = FrameTransforms()
    tf.ParseFromString(topics[S.TOPIC_TF][-1][2].data)
    frames = {t.child_frame_id: t for t in tf.transforms}
    assert WRIST in frames and all(t.parent_frame_id == "world" for t in tf.transforms)
    red = STATE_COLOURS[1]
    reds = set()
    for _, _, m in topics[S.TOPIC_SCENE]:
        su = SceneUpdate()
        su.ParseFromString(m.data)
        assert len(su.entities) == len(frames)
        for e in su.entities:
            assert e.frame_locked and e.frame_id == e.id
            prims = [*e.cubes, *e.cylinders, *e.spheres]
            assert prims, f"{e.id}: no geometry"
            c = prims[0].color
            if (round(c.r, 3), round(c.g, 3), round(c.b, 3)) == tuple(round(x, 3) for x in red[:3]):
                reds.add(e.id)
    assert WRIST in reds, f"the hit link never drawn red (red: {sorted(reds)})"


def test_read_recording_gives_back_the_session(recorded):
    path, keep, hits, events, done = recorded
    rec = read_recording(path)
    assert rec.complete and rec.notes == () and rec.robot == "THORMANG3"
    stamps = [round(t * 1e9) for t in rec.t]
    cycles = _recorded_cycles(keep, stamps)
    assert len(cycles) == done["cycles"] == rec.n_cycles
    assert [j.name for j in rec.joints] == [j.name for j in cycles[0].joints]
    assert [j.id for j in rec.joints] == [j.id for j in cycles[0].joints]
    assert rec.joints[0].link == cycles[0].joints[0].link
    np.testing.assert_array_equal(rec.q, [c.sample.q for c in cycles])
    np.testing.assert_array_equal(rec.qd, [c.sample.qd for c in cycles])
    np.testing.assert_array_equal(rec.tau, [c.sample.tau for c in cycles])
    np.testing.assert_array_equal(rec.q_des, [c.sample.q_des for c in cycles])
    np.testing.assert_array_equal(rec.flags, [c.out.collision for c in cycles])
    assert rec.flags.any()
    # qpos at the 3D rate: each cycle holds the newest recorded sample at or before it.
    every = 4
    np.testing.assert_array_equal(rec.qpos[::every], [c.sample.qpos for c in cycles[::every]])
    assert rec.settings["window"] == 20 and rec.settings["dt"] == 0.008
    assert "policy" not in rec.settings and rec.metadata["detector"]["policy"]
    assert rec.hits[-1] == hits[-1]
    assert [o["kind"] for o in rec.operator] == ["recording", "hit", "config", "recording"]
    assert rec.events and all(e["event_id"] in {x["event_id"] for x in events} for e in rec.events)
    assert "<mujoco" in rec.metadata["model_xml"]
    # Samples the detector held before the first recorded cycle (for a replay's block phase).
    assert rec.metadata["detector_samples_held"] == cycles[0].index


def test_the_hits_event_says_which_joints_the_residual_flagged(recorded):
    # The simulator's default runs the residual beside the conditions: the hard wrist hit's
    # event marks the joints it flagged (the Events tab's R), on the API and in /events.
    path, _, _, events, _ = recorded
    joints = [j for ev in events for j in ev["joints"]]
    assert joints and all(isinstance(j["residual"], bool) for j in joints)
    assert any(j["residual"] for j in joints)
    topics, *_ = _topic_messages(path)
    recorded_joints = [
        j for _, _, m in topics[S.TOPIC_EVENTS] for j in json.loads(m.data).get("joints", ())
    ]
    assert any(j.get("residual") for j in recorded_joints)
