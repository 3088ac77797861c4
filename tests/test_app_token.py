"""The operator token, on a real server started with `--token`, and from the environment."""

from __future__ import annotations

import json
import signal

import httpx
import pytest
from websockets.sync.client import connect as ws_connect

from app.testing import ServerProcess

pytestmark = pytest.mark.slow

TOKEN = "s3cret-token"
WRITES = [
    ("PUT", "/api/config", {"n_sigmas": 3.0}),
    ("POST", "/api/hits", {"link": "r_arm_wr_p_link", "intensity": "light"}),
    ("POST", "/api/motion", {"name": "idle"}),
    ("POST", "/api/planned", {"joints": [13], "duration": 0.5}),
    ("POST", "/api/stop/clear", None),
]


@pytest.fixture(scope="module")
def server():
    with ServerProcess("--headless", "--fast", "--token", TOKEN) as srv:
        yield srv


@pytest.fixture(scope="module")
def api(server):
    with httpx.Client(base_url=server.url, timeout=10.0) as c:
        yield c


@pytest.mark.parametrize(("method", "path", "body"), WRITES)
def test_writes_need_the_token(api, method, path, body):
    hits = len(api.get("/api/hits").json())
    r = api.request(method, path, json=body)
    assert r.status_code == 401 and "token" in r.json()["detail"]
    assert r.headers["www-authenticate"] == "Bearer"
    r = api.request(method, path, json=body, headers={"Authorization": "Bearer wrong"})
    assert r.status_code == 401 and "wrong" in r.json()["detail"]
    assert len(api.get("/api/hits").json()) == hits  # nothing happened
    r = api.request(method, path, json=body, headers={"Authorization": f"Bearer {TOKEN}"})
    assert r.status_code == 200, r.text
    r = api.request(method, path, json=body, headers={"X-Jointguard-Token": TOKEN})
    assert r.status_code == 200, r.text


def test_unauthorised_bad_input_is_401_not_422(api):
    assert api.put("/api/config", json={"window": 1}).status_code == 401


def test_reads_and_the_stream_stay_open(server, api):
    for path in ("/api/health", "/api/robot", "/api/state", "/api/config", "/api/hits"):
        assert api.get(path).status_code == 200, path
    assert api.get("/api/events").status_code == 200
    with ws_connect(server.url.replace("http://", "ws://") + "/api/stream") as ws:
        assert len(json.loads(ws.recv(timeout=10))["joints"]) == 29


def test_token_from_the_environment_and_clean_sigint():
    srv = ServerProcess("--headless", "--fast", env={"JOINTGUARD_TOKEN": "from-env"}).start()
    try:
        r = httpx.put(srv.url + "/api/config", json={"n_sigmas": 3.0})
        assert r.status_code == 401
        r = httpx.put(
            srv.url + "/api/config",
            json={"n_sigmas": 3.0},
            headers={"X-Jointguard-Token": "from-env"},
        )
        assert r.status_code == 200
    finally:
        code = srv.stop(signal.SIGINT)
    assert code == 0
    assert any("jointguard: stopped" in line for line in srv.lines)


def test_sigterm_stops_cleanly(server):
    code = server.stop(signal.SIGTERM)
    assert code == 0, "\n".join(server.lines[-20:])
    assert any("jointguard: stopped" in line for line in server.lines)
