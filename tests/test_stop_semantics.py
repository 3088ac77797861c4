"""Protective stop as a first-class state: what latches it, what it refuses, and that
clearing it leaves the robot holding its pose (in-process API on the real simulator)."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient
from polling import wait_for

from app.api import create_app
from app.reaction import Reaction
from app.session import Session
from app.settings import AppSettings
from sim.robot import detector_calibration

WRIST = "r_arm_wr_p_link"


def test_reaction_status_names_the_stop_and_the_held_chains():
    names = ["r_arm_sh_p1", "r_arm_wr_p", "head_y", "l_leg_kn_p"]
    r = Reaction(names, "stop", hold_time=0.5)
    assert r.status()["stop"] is None and not r.status()["latched"]
    r.update(2.5, np.array([False, True, False, False]))
    st = r.status()
    assert st["latched"] and st["stop"] == {"t": 2.5, "joints": ["r_arm_wr_p"]}
    assert set(st["held"]) == set(names)
    assert st["chains"]["right_arm"] == {"since": 2.5, "flagged": ["r_arm_wr_p"]}
    assert st["chains"]["head"]["flagged"] == []
    r.update(3.0, np.array([True, False, False, False]))  # a later flag: the cause stays
    assert r.status()["stop"]["t"] == 2.5
    r.clear_stop(4.0)
    st = r.status()
    assert not st["latched"] and st["stop"] is None and st["last_cleared"] == 4.0


def test_hold_policy_status_says_which_chain_holds_since_when():
    r = Reaction(["r_arm_wr_p", "head_y"], "hold", hold_time=0.5)
    r.update(1.0, np.array([True, False]))
    st = r.status()
    assert st["held"] == ["r_arm_wr_p"] and not st["latched"]
    assert st["chains"] == {"right_arm": {"since": 1.0, "flagged": ["r_arm_wr_p"]}}
    r.update(1.6, np.array([False, False]))
    assert r.status()["chains"] == {} and r.status()["held"] == []


def test_a_replay_seek_releases_holds_but_not_a_latched_stop():
    r = Reaction(["r_arm_wr_p", "head_y"], "hold", hold_time=5.0)
    r.update(1.0, np.array([True, False]))
    assert r.chains_held
    r.release_holds()
    assert not r.chains_held and r.status()["chains"] == {} and not r.held.any()
    r.update(1.1, np.array([False, False]))  # the earlier flag does not bring it back
    assert not r.chains_held
    r.set_policy("stop")
    r.update(2.0, np.array([False, True]))
    r.release_holds()
    assert r.latched and r.held.all() and r.status()["stop"]["joints"] == ["head_y"]


@pytest.fixture(scope="module")
def session():
    settings = AppSettings(fast=True, seed=3, detector={"floor": detector_calibration()["floor"]})
    with Session(settings) as s:
        yield s


@pytest.fixture(scope="module")
def api(session):
    with TestClient(create_app(session), base_url="http://127.0.0.1") as c:
        yield c


def _t(api) -> float:
    return api.get("/api/health").json()["t"]


def test_stop_refuses_motions_and_clear_keeps_the_pose(session, api):
    assert api.put("/api/config", json={"policy": "monitor"}).status_code == 200
    assert api.post("/api/motion", json={"name": "wave"}).status_code == 200
    t = _t(api)
    wait_for(lambda: _t(api) > t + 1.0)  # waving, past the detector's warm-up
    try:
        assert api.put("/api/config", json={"policy": "stop"}).status_code == 200
        t = _t(api)
        session.hit(WRIST, intensity="hard")
        h = wait_for(lambda: (x := api.get("/api/health").json())["reaction"]["latched"] and x)
        stop = h["reaction"]["stop"]
        assert stop["t"] >= t and stop["joints"], stop
        assert set(h["reaction"]["held"]) == {j.name for j in session.joints}

        # While latched: motions and targets are refused (409) with the reason.
        r = api.post("/api/motion", json={"name": "idle"})
        assert r.status_code == 409 and "protective stop" in r.json()["detail"], r.text
        assert stop["joints"][0] in r.json()["detail"]
        r = api.post("/api/motion", json={"targets": {"head_y": 0.1}})
        assert r.status_code == 409 and "protective stop" in r.json()["detail"], r.text

        # Clear once the hit is over (no event open), as a supervisor would: one clear is
        # enough, and the robot stays put with the `stop` policy still in force.
        wait_for(lambda: not any(e["open"] for e in api.get("/api/events").json()), timeout=20)
        r = api.post("/api/stop/clear")
        assert r.status_code == 200 and r.json()["cleared"] is True
        # Cleared: the robot holds the pose it stopped in; the wave does not resume.
        first = np.array([j["desired"] for j in api.get("/api/state").json()["joints"]])
        t1 = _t(api)
        wait_for(lambda: _t(api) > t1 + 1.0)
        s = api.get("/api/state").json()
        later = np.array([j["desired"] for j in s["joints"]])
        assert np.abs(later - first).max() < 1e-3, np.abs(later - first).max()
        assert not s["stop_latched"] and not api.get("/api/health").json()["reaction"]["held"]
        # ... until the operator starts a motion again. (`monitor` first: the paper's
        # thresholds, learnt while the robot stood still, flag a motion's onset.)
        assert api.put("/api/config", json={"policy": "monitor"}).status_code == 200
        assert api.post("/api/motion", json={"name": "wave"}).status_code == 200
        t2 = _t(api)
        wait_for(lambda: _t(api) > t2 + 0.5)
        moved = np.array([j["desired"] for j in api.get("/api/state").json()["joints"]])
        assert np.abs(moved - later).max() > 0.01
    finally:
        api.put("/api/config", json={"policy": "hold"})
        api.post("/api/stop/clear")
        api.post("/api/motion", json={"name": "idle"})
