"""In-process API tests (TestClient) on a real Session: the real simulator or a replay of it."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.api import create_app
from app.api.deps import get_settings
from app.replay import ArraySource
from app.session import Session
from app.settings import AppSettings
from app.sources import SimSource
from app.testing import LOOPBACK
from web.protocol import ViewFrame


@pytest.fixture(scope="module")
def session():
    with Session(AppSettings(fast=True, seed=5)) as s:
        yield s


@pytest.fixture
def client(session):
    app = create_app(session)
    with TestClient(app, base_url=LOOPBACK) as c:
        yield c
    app.dependency_overrides.clear()


def test_settings_dependency_override_turns_the_token_on(session, client):
    client.app.dependency_overrides[get_settings] = lambda: AppSettings(token="tok")
    assert client.put("/api/config", json={"n_sigmas": 3.0}).status_code == 401
    ok = client.put("/api/config", json={"n_sigmas": 3.0}, headers={"Authorization": "Bearer tok"})
    assert ok.status_code == 200
    assert client.get("/api/config").status_code == 200  # reads stay open


def test_config_change_is_in_force_when_the_call_returns(session, client):
    r = client.put("/api/config", json={"window": 30, "update": "sliding"})
    try:
        assert r.status_code == 200 and r.json()["window"] == 30
        assert session._det.cfg.window == 30 and session._det.cfg.update == "sliding"
    finally:
        client.put("/api/config", json={"window": 20, "update": "block"})
    assert session._det.cfg.window == 20


def test_view_frame_fits_the_web_protocol(session):
    f = session.latest()
    assert isinstance(f, ViewFrame)
    n = len(session.joints)
    assert n == 29 and f.qpos.shape == (session.model.nq,)
    names = ("q", "qd", "tau", "q_des", "tau_filtered", "collision", "fault", "planned")
    for name in (*names, "attention"):
        assert getattr(f, name).shape == (n,), name
    for name in ("values", "thresholds", "conditions", "ranges"):
        assert getattr(f, name).shape == (n, 3), name
    assert f.health["source"] == "sim" and f.config["window"] == 20
    assert f.policy == "hold" and not f.stop_latched
    assert session.latest() is f or session.latest().cycle > f.cycle  # cached per cycle


def test_stream_through_testclient(client):
    with client.websocket_connect("ws://127.0.0.1/api/stream?every=3") as ws:
        cycles = [json.loads(ws.receive_text())["cycle"] for _ in range(5)]
    assert all(c % 3 == 0 for c in cycles) and cycles == sorted(set(cycles))


def test_a_closed_session_answers_503(session):
    s = Session(AppSettings(fast=True))
    s.start()
    s.close()
    with TestClient(create_app(s), base_url=LOOPBACK) as c:
        r = c.put("/api/config", json={"n_sigmas": 2.0})
        assert r.status_code == 503 and "not running" in r.json()["detail"]
        assert c.get("/api/health").json()["status"] == "stopped"


# -- a replay source ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def replay():
    sim = SimSource(seed=2)
    cycles = [sim.next_cycle() for _ in range(400)]
    stack = {k: np.array([getattr(c, k) for c in cycles]) for k in ("t", "q", "qd", "tau", "q_des")}
    src = ArraySource(
        sim.joints,
        qpos=np.array([c.qpos for c in cycles]),
        model=sim.model,
        links=sim.links,
        loop=True,
        **stack,
    )
    with (
        Session(AppSettings(fast=True), source=src) as s,
        TestClient(create_app(s), base_url=LOOPBACK) as c,
    ):
        yield c


def test_replay_reports_its_source(replay):
    assert replay.get("/api/health").json()["source"] == "replay"
    state = replay.get("/api/state").json()
    assert len(state["joints"]) == 29 and state["source"] == "replay"


@pytest.mark.parametrize(
    ("path", "body"),
    [
        ("/api/hits", {"link": "r_arm_wr_p_link", "intensity": "hard"}),
        ("/api/motion", {"name": "wave"}),
        ("/api/motion", {"targets": {"head_y": 0.2}}),
    ],
)
def test_hits_and_teleoperation_while_replaying_are_409(replay, path, body):
    r = replay.post(path, json=body)
    assert r.status_code == 409
    assert "simulated robot" in r.json()["detail"] and "replay" in r.json()["detail"]


def test_replay_still_takes_settings_and_planned_contact(replay):
    assert replay.put("/api/config", json={"fusion": "any"}).json()["fusion"] == "any"
    r = replay.post("/api/planned", json={"joints": [13], "duration": 1.0})
    assert r.status_code == 200
    assert replay.post("/api/stop/clear").json()["cleared"] is False


def test_presets_bring_back_the_paper_and_the_shipped_default(session, client):
    from detector import DetectorConfig
    from sim.robot import detector_calibration

    # Earlier tests share this session: "startup" is how it started, whatever they changed.
    start = client.put("/api/config", json={"preset": "startup"}).json()
    try:
        r = client.put("/api/config", json={"preset": "paper", "window": 30})
        assert r.status_code == 200, r.text
        paper = {**DetectorConfig(window=30).to_dict(), "policy": start["policy"]}
        assert {k: r.json()[k] for k in paper if k != "hold_time"} == {
            k: v for k, v in paper.items() if k != "hold_time"
        }
        r = client.put("/api/config", json={"preset": "default"})
        shipped = DetectorConfig(**detector_calibration(residual=True)).to_dict()
        assert all(r.json()[k] == v for k, v in shipped.items())
        assert client.put("/api/config", json={"preset": "tuned"}).status_code == 422
    finally:
        client.put("/api/config", json={"preset": "startup"})
    assert client.get("/api/config").json() == start


def test_a_hit_point_far_from_its_link_is_refused_naming_point(client):
    before = len(client.get("/api/hits").json())
    r = client.post("/api/hits", json={"link": "r_arm_wr_p_link", "point": [100, 100, 100]})
    assert r.status_code == 422, r.text
    d = r.json()["detail"][0]
    assert "point" in d["loc"] and "away from r_arm_wr_p_link" in d["msg"], d
    assert len(client.get("/api/hits").json()) == before
    r = client.post("/api/hits", json={"link": "imu_link"})  # no geometry to hit
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "link"], r.text


def test_null_is_a_setting_value_only_where_the_schema_offers_it(session, client):
    props = client.get("/openapi.json").json()["components"]["schemas"]["ConfigUpdate"][
        "properties"
    ]
    nullable = {k for k, v in props.items() if {"type": "null"} in v.get("anyOf", [])}
    per_joint = ("threshold", "gate", "servo_kp", "servo_kv", "servo_limit")
    assert nullable == {f"residual_{name}" for name in per_joint}
    before = client.get("/api/config").json()
    for field in ("grace", "window", "scale", "policy", "preset"):
        r = client.put("/api/config", json={field: None})
        assert r.status_code == 422, field
        assert r.json()["detail"][0]["loc"] == ["body", field]
    assert client.get("/api/config").json() == before
