"""`recordings.replay.ReplaySource` on its own: transport, clocks, pacing (no session loop)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from replay_helpers import sim_recording, sim_run

from recordings.recording import RecordedJoint, Recording
from recordings.replay import ReplaySource, check_speed


@pytest.fixture(scope="module")
def rec():
    return sim_recording(sim_run())


def drain(src, limit=10_000):
    out = []
    for _ in range(limit):
        c = src.next_cycle()
        if c is None:
            break
        out.append(c)
    return out


def test_plays_every_row_once_then_ends(rec):
    src = ReplaySource(rec)
    cycles = drain(src)
    assert [c.index for c in cycles] == list(range(rec.n_cycles))
    assert np.array_equal([c.t for c in cycles], rec.t)  # no seek: session clock = recording's
    assert all(np.array_equal(c.recorded_collision, rec.flags[c.index]) for c in cycles)
    assert cycles[0].restart and not any(c.restart for c in cycles[1:])
    assert src.ended and src.next_cycle() is None
    st = src.status()
    assert st["ended"] and not st["playing"] and st["position"] == rec.t[-1]


def test_pause_gives_no_cycle_without_ending_and_step_gives_exactly_one(rec):
    src = ReplaySource(rec)
    drain_n = [src.next_cycle() for _ in range(5)]
    src.pause()
    assert src.next_cycle() is None and not src.ended
    src.step()
    c = src.next_cycle()
    assert c is not None and c.index == drain_n[-1].index + 1
    assert src.next_cycle() is None and not src.ended
    src.play()
    assert src.next_cycle().index == c.index + 1


def test_seek_lands_on_the_first_cycle_at_or_after_t_and_restarts(rec):
    src = ReplaySource(rec)
    drain(src, 300)
    src.pause()
    target = float(rec.t[100]) - 1e-4
    src.seek(target)
    c = src.next_cycle()  # paused: the cycle at the target is delivered once
    assert c.index == 100 and c.restart and c.t_recording == rec.t[100]
    assert c.t > rec.t[299]  # session time kept increasing across the backward seek
    assert src.next_cycle() is None
    with pytest.raises(ValueError, match="within the recording"):
        src.seek(float(rec.t[-1]) + 1.0)
    with pytest.raises(ValueError, match="within the recording"):
        src.seek(math.nan)


def test_a_forward_seek_keeps_the_recording_clock(rec):
    src = ReplaySource(rec)
    drain(src, 10)
    src.seek(float(rec.t[200]))
    c = src.next_cycle()
    assert c.index == 200 and c.t == rec.t[200] and c.restart


def test_loop_wraps_with_a_restart_and_increasing_time(rec):
    src = ReplaySource(rec, loop=True)
    cycles = drain(src, 2 * rec.n_cycles + 5)
    assert len(cycles) == 2 * rec.n_cycles + 5
    assert np.all(np.diff([c.t for c in cycles]) > 0)
    wrap = cycles[rec.n_cycles]
    assert wrap.index == 0 and wrap.restart
    assert wrap.t == pytest.approx(rec.t[-1] + rec.dt)


def test_pace_follows_the_stamps_and_the_speed(rec):
    t = np.array([0.0, 0.01, 0.03, 0.04])
    n = len(rec.joints)
    short = Recording("x", "THORMANG3", rec.joints, t, *(np.zeros((4, n)) for _ in range(4)))
    src = ReplaySource(short, speed=2.0)
    src.next_cycle()
    assert src.pace() == pytest.approx(0.005)  # (0.01 - 0) / 2
    src.next_cycle()
    assert src.pace() == pytest.approx(0.01)  # (0.03 - 0.01) / 2
    src.set_speed(math.inf)
    assert src.pace() == 0.0
    assert src.status()["speed"] == "max"


@pytest.mark.parametrize("bad", [0.1, 0, -1, 5000, math.nan, "fast"])
def test_speed_outside_the_range_is_refused(bad):
    with pytest.raises(ValueError, match="speed"):
        check_speed(bad)


def test_recorded_settings_become_the_detector_defaults(rec):
    src = ReplaySource(rec)
    assert "dt" not in src.detector_defaults
    assert src.detector_defaults["floor"] == rec.settings["floor"]
    assert src.dt == rec.settings["dt"]


def test_qpos_is_built_from_joint_positions_when_the_file_has_none(rec):
    import sim

    model = sim.build_model(sim.SimConfig())
    bare = Recording("x", rec.robot, rec.joints, rec.t, rec.q, rec.qd, rec.tau, rec.q_des)
    c = ReplaySource(bare, model=model).next_cycle()
    assert c.qpos.shape == (model.nq,)
    import mujoco

    jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, rec.joints[4].name)
    assert c.qpos[model.jnt_qposadr[jid]] == rec.q[0, 4]


def test_a_robot_that_is_not_ours_replays_without_a_model():
    joints = tuple(RecordedJoint(i + 1, f"j{i}") for i in range(3))
    t = np.arange(5) * 0.01
    r = Recording("x", "unknown", joints, t, *(np.ones((5, 3)) for _ in range(4)))
    src = ReplaySource(r)
    assert src.model is None and src.links == ()
    assert src.next_cycle().qpos is None


@pytest.mark.parametrize("text", ["inf", "Infinity", "nan"])
def test_serve_speed_inf_is_refused_in_favour_of_max(text):
    import argparse

    from app.replay import open_replay

    args = argparse.Namespace(speed=text, replay="unused.mcap")
    with pytest.raises(ValueError, match="'max' plays as fast as possible"):
        open_replay(args)
