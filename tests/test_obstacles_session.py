"""Obstacles through the session and the HTTP API (real MuJoCo, real detector): the
reaction policies against the same contact, events matched to contacts, bad input refused
with the scene unchanged, and the /contacts recording topic read back by the mcap reader."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient
from mcap.reader import make_reader

from app.api import create_app
from app.session import Session
from app.settings import AppSettings, Policy
from app.sources import SimSource
from app.testing import LOOPBACK
from recordings import schemas as S
from sim.obstacles import MAX_OBSTACLES, ObstacleSpec
from tests.polling import wait_for

# In the wave's outward swing only (first touch about 2.1 s), clear of the arm's rise.
IN_PATH = (-0.02, -0.53, 1.49)
UNTIL = 2.8  # s of session time: the first touch and its clamp


def _run(policy: Policy, record_dir=None) -> tuple[list[dict], list[dict], dict | None]:
    settings = AppSettings(fast=True, headless=True, policy=policy, record_dir=record_dir)
    with Session(settings, source=SimSource(seed=1, motion="wave")) as s:
        wait_for(lambda: s.t > 0)
        if record_dir is not None:
            s.start_recording(sender="test")
        s.add_obstacle(ObstacleSpec("sphere", (0.10,), IN_PATH, region="hand"), sender="test")
        wait_for(lambda: s.t > UNTIL, what=f"{UNTIL} s of session time")
        done = s.stop_recording(sender="test") if record_dir is not None else None
        wait_for(lambda: s.contacts() and s.contacts()[0]["event_id"] is not None, timeout=10)
        return s.contacts(), s.events(), done


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("obstacle_rec")
    return {
        "monitor": _run("monitor"),
        "hold": _run("hold", record_dir=d),
        "stop": _run("stop"),
        "retract": _run("retract"),
        "dir": d,
    }


def test_same_contact_for_every_policy(runs):
    firsts = [runs[p][0][0] for p in ("monitor", "hold", "stop")]
    assert len({c["t_contact"] for c in firsts}) == 1  # same seed: the same first touch
    assert all(c["link"].startswith("r_arm_") for c in firsts)


@pytest.mark.parametrize("policy", ["hold", "stop"])
def test_monitor_peak_exceeds_the_reacting_policies_peak(runs, policy):
    monitor, reacting = runs["monitor"][0][0], runs[policy][0][0]
    assert monitor["peak_force"] > reacting["peak_force"]
    assert monitor["t_reaction"] is None
    # The hold takes effect at the physics step right after the flagged cycle.
    assert reacting["t_flag"] is not None and reacting["reaction_latency_cycles"] <= 1
    assert reacting["t_stopped"] is not None and reacting["t_stopped"] >= reacting["t_reaction"]


def test_retract_ends_the_clamp_that_hold_keeps(runs):
    hold, retract = runs["hold"][0][0], runs["retract"][0][0]
    assert retract["t_contact"] == hold["t_contact"]
    assert retract["t_reaction"] == hold["t_reaction"]  # the same flag, the same cycle
    # holding in place keeps pressing into the fixed obstacle; backing off ends the contact
    assert hold["duration"] > 0.3 and retract["duration"] < hold["duration"] / 4
    assert retract["impulse"] < hold["impulse"] / 4


def test_contacts_and_events_are_matched(runs):
    contacts, events, _ = runs["monitor"]
    c = contacts[0]
    ev = next(e for e in events if e["event_id"] == c["event_id"])
    assert ev["contact_id"] == c["contact_id"]
    assert c["t_flag"] >= c["t_contact"] - 0.008 and c["detection_latency"] < 0.5
    assert 0.0 <= c["peak_after_flag_share"] <= 1.0
    assert c["kind"] == "quasi_static" and c["verdict"] in ("within", "exceeded")


def test_stream_state_carries_the_contact():
    with (
        Session(
            AppSettings(fast=True, headless=True), source=SimSource(seed=1, motion="wave")
        ) as s,
        TestClient(create_app(s), base_url=LOOPBACK) as c,
    ):
        wait_for(lambda: s.t > 0)
        s.add_obstacle(ObstacleSpec("sphere", (0.10,), IN_PATH), sender="test")
        wait_for(lambda: s.t > 1.9, what="the arm near the obstacle")
        with c.websocket_connect("ws://127.0.0.1/api/stream") as ws:
            for _ in range(2000):
                state = json.loads(ws.receive_text())
                if state.get("contacts"):
                    break
    got = state["contacts"][0]
    assert got["link"].startswith("r_arm_") and got["peak_force"] > 0
    assert got["t_contact"] <= state["t"]


def test_recording_has_the_contacts_topic(runs):
    _, _, done = runs["hold"]
    contacts = runs["hold"][0]
    assert done is not None and done["complete"]
    with open(runs["dir"] / done["file"], "rb") as f:
        reader = make_reader(f)
        msgs = [
            (schema, json.loads(m.data))
            for schema, ch, m in reader.iter_messages(topics=[S.TOPIC_CONTACTS])
        ]
    assert msgs and msgs[0][0].encoding == "jsonschema"
    last = {}
    for _, d in msgs:
        last[d["contact_id"]] = d
    first = contacts[0]
    got = last[first["contact_id"]]
    assert got["link"] == first["link"] and got["t_contact"] == first["t_contact"]
    assert got["peak_force"] > 0


@pytest.fixture(scope="module")
def api():
    with (
        Session(AppSettings(fast=True, headless=True)) as s,
        TestClient(create_app(s), base_url=LOOPBACK) as c,
    ):
        yield c


GOOD = {"shape": "box", "size": [0.1, 0.1, 0.1], "position": [0.8, 0.8, 0.5]}


@pytest.mark.parametrize(
    "change, field",
    [
        ({"region": "toe"}, "region"),
        ({"size": [0.0, 0.1, 0.1]}, "size"),
        ({"size": [0.1, 3.0, 0.1]}, "size"),
        ({"position": [0.0, 0.0, 99.0]}, "position"),
        ({"shape": "cone"}, "shape"),
        ({"colour": "red"}, "colour"),
    ],
)
def test_bad_obstacle_is_refused_naming_the_field_and_nothing_changes(api, change, field):
    before = api.get("/api/obstacles").json()
    r = api.post("/api/obstacles", json={**GOOD, **change})
    assert r.status_code == 422, r.text
    assert field in r.json()["detail"][0]["loc"]
    assert api.get("/api/obstacles").json() == before


def test_an_obstacle_inside_the_robot_is_refused_naming_position(api):
    r = api.post("/api/obstacles", json={"shape": "sphere", "size": [0.5], "position": [0, 0, 1]})
    assert r.status_code == 422, r.text
    d = r.json()["detail"][0]
    assert d["loc"] == ["body", "position"] and "inside" in d["msg"] and "_link" in d["msg"]
    assert api.get("/api/obstacles").json() == []


def test_non_finite_pose_is_refused(api):
    body = b'{"shape": "sphere", "size": [0.1], "position": [NaN, 0, 1]}'
    r = api.post("/api/obstacles", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422
    assert api.get("/api/obstacles").json() == []


def test_place_move_delete_and_the_pool_limit(api):
    r = api.post("/api/obstacles", json=GOOD)
    assert r.status_code == 200
    oid = r.json()["id"]
    moved = api.patch(f"/api/obstacles/{oid}", json={"position": [0.9, 0.7, 0.6]}).json()
    assert moved["position"] == pytest.approx([0.9, 0.7, 0.6], abs=1e-6)
    bad = api.patch(f"/api/obstacles/{oid}", json={"position": [0.9, 0.7, -1.0]})
    assert bad.status_code == 422
    assert api.get("/api/obstacles").json()[0]["position"] == pytest.approx([0.9, 0.7, 0.6])
    assert api.patch("/api/obstacles/999", json={"position": [0, 0, 1]}).status_code == 404
    for i in range(MAX_OBSTACLES - 1):
        ok = api.post("/api/obstacles", json={**GOOD, "position": [-1.0, -1.4 + 0.3 * i, 0.3]})
        assert ok.status_code == 200
    full = api.post("/api/obstacles", json=GOOD)
    assert full.status_code == 409 and "remove one" in full.json()["detail"]
    assert len(api.get("/api/obstacles").json()) == MAX_OBSTACLES
    assert api.delete(f"/api/obstacles/{oid}").json() == {"id": oid, "removed": True}
    assert api.delete(f"/api/obstacles/{oid}").status_code == 404
    assert len(api.get("/api/obstacles").json()) == MAX_OBSTACLES - 1
    assert api.get("/api/contacts").json() == []  # nothing near the robot
