"""Replay through a real Session and the HTTP API (TestClient): recorded flags reproduced,
changed settings beside the recorded flags, transport (pause, step, seek, speed, loop)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient
from polling import wait_for
from replay_helpers import sim_recording, sim_run

from app.api import create_app
from app.evaluate import hit_intensity
from app.session import Session
from app.settings import AppSettings
from detector import DetectorConfig, detect
from recordings.loader import read_any
from recordings.replay import ReplaySource, comparable_from

LOOPBACK = "http://127.0.0.1"  # the API only answers requests for a loopback Host
HITS = ((1.2, "r_arm_wr_p_link"), (2.6, "l_arm_el_y_link"))


class Collect:
    """A sink keeping what each cycle flagged (new and recorded) by recording row."""

    def __init__(self) -> None:
        self.rows: list[tuple[int, np.ndarray, np.ndarray | None, bool]] = []
        self.lock = threading.Lock()

    def on_cycle(self, c) -> None:
        s = c.sample
        with self.lock:
            self.rows.append((s.index, c.out.collision.copy(), s.recorded_collision, s.restart))

    def close(self) -> None:
        pass

    def since(self, n: int):
        with self.lock:
            return list(self.rows[n:])


@pytest.fixture(scope="module")
def rec():
    return sim_recording(sim_run(cycles=500, hits=HITS))


def run_to_end(session: Session, timeout: float = 60.0) -> None:
    wait_for(lambda: session.health()["source_ended"], timeout=timeout, what="the replay's end")


def test_replay_with_the_recorded_settings_reproduces_the_recorded_flags(rec):
    assert rec.flags.any(), "the run must flag something for the comparison to mean anything"
    sink = Collect()
    settings = AppSettings(fast=True, policy="monitor")
    with Session(settings, source=ReplaySource(rec), sinks=[sink]) as s:
        run_to_end(s)
        assert s.config()["floor"] == list(rec.settings["floor"])
    rows = sink.rows
    assert [r[0] for r in rows] == list(range(rec.n_cycles))
    new = np.array([r[1] for r in rows])
    recorded = np.array([r[2] for r in rows])
    assert np.array_equal(new, recorded)
    assert np.array_equal(recorded, rec.flags)


@pytest.mark.parametrize("update", ["block", "sliding"])
def test_a_session_recorded_by_the_recorder_replays_to_its_own_flags(tmp_path, update):
    """Recorded live from mid-session (the live detector was warm; with block updates its
    blocks began wherever its sample count said, which the file's `detector_samples_held`
    tells the replay), read back from MCAP, replayed: identical once a fresh detector is
    ready on the same blocks (at most two windows in) and its residual's adaptive limit has
    its history."""
    settings = AppSettings(fast=True, policy="monitor", record_dir=tmp_path)
    with Session(settings) as live:
        live.set_config({"update": update}, sender="test")
        wait_for(lambda: live.t > 0.2, timeout=30)
        live.start_recording(sender="test")
        t0 = live.t
        wait_for(lambda: live.t > t0 + 1.0, timeout=30)  # the hit after the warm-up
        live.hit("r_arm_wr_p_link", intensity="hard", sender="test")
        wait_for(lambda: live.t > t0 + 2.6, timeout=60)
        live.stop_recording(sender="test")
    (path,) = tmp_path.glob("*.mcap")
    recorded = read_any(path)
    assert recorded.flags is not None and recorded.flags.any()
    assert recorded.settings["update"] == update and recorded.hits
    sink = Collect()
    with Session(
        AppSettings(fast=True, policy="monitor"), source=ReplaySource(recorded), sinks=[sink]
    ) as s:
        run_to_end(s)
    m = int(recorded.settings["window"])
    held = recorded.metadata["detector_samples_held"]
    cfg = DetectorConfig(**recorded.settings)
    # Ready on the recorded blocks, and the residual's adaptive limit warm (W + G cycles).
    warm = max(m, cfg.adaptive_cycles + cfg.adaptive_guard_cycles)
    assert cfg.uses_residual and warm > m
    ready = warm + ((-held) % m if update == "block" else 0)
    assert comparable_from(recorded, cfg) == ready
    new = np.array([r[1] for r in sink.rows])
    assert len(new) == recorded.n_cycles
    differ = np.argwhere(new[ready:] != recorded.flags[ready:]) + np.array([ready, 0])
    assert not len(differ), f"(cycle, joint) differing: {differ[:10].tolist()}"
    assert recorded.flags[ready:].any()  # the hit lies after that: something to compare


def test_settings_changed_while_recording_are_replayed_at_the_same_cycle(tmp_path):
    settings = AppSettings(fast=True, policy="monitor", record_dir=tmp_path)
    with Session(settings) as live:
        wait_for(lambda: live.t > 0.2, timeout=30)
        live.start_recording(sender="test")
        t0 = live.t
        wait_for(lambda: live.t > t0 + 0.5, timeout=30)
        live.set_config({"window": 30, "n_sigmas": 2.5}, sender="test")
        wait_for(lambda: live.t > t0 + 1.0, timeout=30)
        live.hit("r_arm_wr_p_link", intensity="hard", sender="test")
        wait_for(lambda: live.t > t0 + 2.2, timeout=60)
        live.stop_recording(sender="test")
    (path,) = tmp_path.glob("*.mcap")
    recorded = read_any(path)
    assert recorded.settings["window"] == 20
    sink = Collect()
    with Session(
        AppSettings(fast=True, policy="monitor"), source=ReplaySource(recorded), sinks=[sink]
    ) as s:
        run_to_end(s)
        assert s.config()["window"] == 30 and s.config()["n_sigmas"] == 2.5
    new = np.array([r[1] for r in sink.rows])
    held = recorded.metadata["detector_samples_held"]
    ready = 20 + (-held) % 20
    assert np.array_equal(new[ready:], recorded.flags[ready:])
    assert recorded.flags[ready:].any()


@pytest.fixture
def replay(rec):
    """A paused replay in a fast session, with its API."""
    sink = Collect()
    src = ReplaySource(rec, playing=False)
    with Session(AppSettings(fast=True, policy="monitor"), source=src, sinks=[sink]) as s:
        with TestClient(create_app(s), base_url=LOOPBACK) as c:
            yield s, c, sink


def post(c, **body):
    r = c.post("/api/replay", json=body)
    assert r.status_code == 200, r.text
    return r.json()


def test_get_replay_describes_the_timeline(rec, replay):
    _, c, _ = replay
    st = c.get("/api/replay").json()
    assert st["file"] == rec.path and st["n_cycles"] == rec.n_cycles
    assert st["start"] == pytest.approx(rec.t[0]) and st["end"] == pytest.approx(rec.t[-1])
    assert st["duration"] == pytest.approx(rec.duration) and not st["playing"]
    assert [m["t"] for m in st["hits"]] == [h["t_contact"] for h in rec.hits]
    # The preset each recorded mallet speed matches (the records hold the speed only).
    assert all(m["intensity"] in ("light", "medium", "hard") for m in st["hits"]), st["hits"]
    assert [m["intensity"] for m in st["hits"]] == [hit_intensity(h) for h in rec.hits]
    assert st["recorded_flags"] is True


def test_paused_nothing_moves_and_step_moves_exactly_one_cycle(replay):
    s, c, sink = replay
    wait_for(lambda: len(sink.rows) == 1, timeout=10)  # paused on the first cycle, shown
    time.sleep(0.2)
    assert len(sink.rows) == 1 and not s.health()["source_ended"]
    post(c, action="step")
    wait_for(lambda: len(sink.rows) == 2, timeout=10)
    post(c, action="step")
    wait_for(lambda: len(sink.rows) == 3, timeout=10)
    time.sleep(0.2)
    assert [r[0] for r in sink.rows] == [0, 1, 2]
    assert c.get("/api/replay").json()["cycle"] == 2
    assert c.get("/api/state").json()["t_recording"] == pytest.approx(0.024)


def test_seek_restarts_the_detector_like_a_fresh_one_from_there(rec, replay):
    s, c, sink = replay
    k0 = 180
    answer = post(c, action="seek", t=float(rec.t[k0]))
    assert answer["cycle"] == k0 and answer["position"] == float(rec.t[k0])  # once applied
    wait_for(lambda: c.get("/api/replay").json()["cycle"] == k0, timeout=10)
    post(c, action="play", speed="max")
    run_to_end(s)
    start = next(i for i, r in enumerate(sink.rows) if r[0] == k0)
    rows = sink.rows[start:]
    assert rows[0][3]  # the restart cycle
    new = np.array([r[1] for r in rows])
    cfg = DetectorConfig(**rec.settings)
    fresh = detect(rec.q[k0:], rec.qd[k0:], rec.tau[k0:], rec.q_des[k0:], cfg).collision
    assert np.array_equal(new, fresh)
    assert fresh.any()  # the second hit lies after k0: something to compare


def test_the_state_carries_the_recorded_flags_of_the_cycle_shown(rec, replay):
    _, c, _ = replay
    k = int(np.flatnonzero(rec.flags.any(axis=1))[0])
    post(c, action="seek", t=float(rec.t[k]))
    wait_for(lambda: c.get("/api/state").json()["t_recording"] == rec.t[k], timeout=10)
    state = c.get("/api/state").json()
    ids = [j.id for j, f in zip(rec.joints, rec.flags[k]) if f]
    assert ids and state["recorded_collided"] == ids
    assert [j["id"] for j in state["joints"] if j["recorded_collision"]] == ids
    assert not any(j["collision"] for j in state["joints"])  # the restarted detector: not ready


def test_changed_settings_show_beside_the_recorded_flags(rec, replay):
    s, c, sink = replay
    r = c.put("/api/config", json={"floor": [0.0, 0.0, 0.0], "n_sigmas": 0.5})
    assert r.status_code == 200
    post(c, action="play", speed="max")
    run_to_end(s)
    new = np.array([r[1] for r in sink.rows])
    recorded = np.array([r[2] for r in sink.rows])
    assert np.array_equal(recorded, rec.flags)
    assert (new & ~recorded).any()  # the looser settings flag where the recording did not
    state = c.get("/api/state").json()
    assert all("recorded_collision" in j for j in state["joints"])
    assert state["recorded_collided"] == [
        j["id"] for j in state["joints"] if j["recorded_collision"]
    ]


def test_speed_loop_and_the_operator_log(replay):
    s, c, _ = replay
    st = post(c, action="set", speed=4, loop=True)
    assert st["speed"] == 4 and st["loop"] and not st["playing"]
    assert post(c, action="set", speed="max")["speed"] == "max"
    kinds = [(a["kind"], a["args"].get("action")) for a in s.operator_log()]
    assert ("replay", "set") in kinds


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"action": "rewind"}, "action"),
        ({"action": "play", "speed": 0.1}, "speed"),
        ({"action": "play", "speed": 5000}, "speed"),
        ({"action": "seek"}, "t"),
        ({"action": "seek", "t": 1e6}, "t"),
        ({"action": "play", "t": 1.0}, "t"),
        ({"action": "play", "volume": 3}, "volume"),
    ],
)
def test_bad_transport_commands_are_422_naming_the_field(replay, body, field):
    _, c, sink = replay
    r = c.post("/api/replay", json=body)
    assert r.status_code == 422, r.text
    assert any(field in d["loc"] for d in r.json()["detail"]), r.json()
    assert [row[0] for row in sink.rows] in ([], [0])  # nothing moved past the first frame


def test_replay_endpoints_are_409_on_the_simulator():
    with Session(AppSettings(fast=True)) as s, TestClient(create_app(s), base_url=LOOPBACK) as c:
        assert c.get("/api/replay").status_code == 409
        r = c.post("/api/replay", json={"action": "pause"})
        assert r.status_code == 409 and "replay" in r.json()["detail"]


def test_serve_replay_refuses_an_unreadable_file_naming_it(tmp_path, capsys):
    from app.cli import main

    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"nothing of the sort")
    with pytest.raises(SystemExit) as e:
        main(["serve", "--headless", "--replay", str(bad)])
    assert e.value.code == 2
    assert str(bad) in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["serve", "--headless", "--replay", str(bad), "--speed", "0.1"])
    assert e.value.code == 2 and "speed" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"action": "seek", "t": "5"}, "t"),  # a string is not a time
        ({"action": "set", "loop": "yes"}, "loop"),
        ({"action": "set", "loop": 1}, "loop"),
        ({"action": "set", "speed": True}, "speed"),
    ],
)
def test_replay_commands_are_strict(replay, body, field):
    _, c, _ = replay
    before = c.get("/api/replay").json()
    r = c.post("/api/replay", json=body)
    assert r.status_code == 422, r.text
    assert any(field in d["loc"] for d in r.json()["detail"]), r.json()
    after = c.get("/api/replay").json()
    assert (after["loop"], after["speed"]) == (before["loop"], before["speed"])


def test_replayed_events_meet_the_recorded_hits_and_a_re_recording_keeps_them(rec, tmp_path):
    src = ReplaySource(rec, playing=False)
    first = rec.hits[0]["t_contact"]
    assert src.hits_known(first - 0.01) == () and src.hits_known(first)[0] == rec.hits[0]
    settings = AppSettings(fast=True, policy="monitor", record_dir=tmp_path)
    with Session(settings, source=src) as s:
        s.start_recording(sender="test")
        s.replay_control("play", sender="test")
        run_to_end(s)
        # Known as the replay passes their contacts, as the live monitor knew them.
        assert [h["hit_id"] for h in s.hits()] == [h["hit_id"] for h in rec.hits]
        matched = {e["hit_id"] for e in s.events()} - {None}
        assert matched == {h["hit_id"] for h in rec.hits}, s.events()
        s.stop_recording(sender="test")
    (path,) = tmp_path.glob("*.mcap")
    again = read_any(path)
    assert [h["hit_id"] for h in again.hits] == [h["hit_id"] for h in rec.hits]


def test_a_hit_replayed_again_after_a_seek_back_meets_its_event_again(rec):
    """Jump to hit (a seek back) replays the hit's detection: its new event is matched to
    the recorded hit again, not shown as a false alarm."""
    src = ReplaySource(rec, playing=False)
    first = rec.hits[0]
    with Session(AppSettings(fast=True, policy="monitor"), source=src) as s:
        s.replay_control("play", sender="test")
        run_to_end(s)
        before = {e["event_id"] for e in s.events()}
        s.replay_control("seek", t=first["t_contact"] - 0.5, sender="test")
        s.replay_control("play", sender="test")
        wait_for(
            lambda: (
                s.health()["source_ended"] and any(e["event_id"] not in before for e in s.events())
            ),
            timeout=60,
            what="the replay's end again, with new events",
        )
        again = [e for e in s.events() if e["event_id"] not in before]
        assert again and {e["hit_id"] for e in again} - {None} == {h["hit_id"] for h in rec.hits}
        assert [h["hit_id"] for h in s.hits()] == [h["hit_id"] for h in rec.hits]
        # Passed again: at this pass's session times, after the first pass's end.
        end = max(e["t_start"] for e in s.events() if e["event_id"] in before)
        assert all(h["t_contact"] > end for h in s.hits())
