"""What a careless script or an attacker sends cannot stall, kill or silently steer the loop.

Each test is a row of the hardening issue, against a real `jointguard serve --headless`
running in real time (125 Hz). The loop's rate is read from `/api/health` before and after
each attack and compared as a ratio (never as a wall-clock limit).
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest
from polling import wait_for

from app.testing import ServerProcess

pytestmark = pytest.mark.slow

WRIST = "r_arm_wr_p_link"
JSON = {"content-type": "application/json"}


@pytest.fixture(scope="module")
def server():
    with ServerProcess("--headless", "--seed", "5", "--policy", "monitor") as srv:
        yield srv


@pytest.fixture(scope="module")
def api(server):
    with httpx.Client(base_url=server.url, timeout=20.0) as c:
        yield c


def settle(api: httpx.Client, seconds: float = 2.0) -> float:
    """The loop's rate over `seconds` of wall time: session seconds per wall second times
    the control rate (cycles per second), from two `/api/health` readings."""
    h0, w0 = api.get("/api/health").json(), time.monotonic()
    time.sleep(seconds)
    h1, w1 = api.get("/api/health").json(), time.monotonic()
    return (h1["t"] - h0["t"]) / h0["control_dt"] / (w1 - w0)


def assert_rate_kept(api: httpx.Client, before: float) -> None:
    """The loop runs at its rate again after an attack: the better of two 2-s readings (one
    can fall on a burst of other work on a shared machine; a lasting slow-down shows in both)."""
    after = max(settle(api), settle(api))
    assert after / before > 0.8, f"loop rate fell from {before:.1f} to {after:.1f} Hz"


def test_far_future_hits_are_refused_with_the_horizon(api):
    before = settle(api)
    codes = []
    for _ in range(200):
        r = api.post("/api/hits", json={"link": WRIST, "at": 1e300})
        codes.append(r.status_code)
    assert set(codes) == {422}
    msg = r.json()["detail"][0]
    assert msg["loc"][-1] == "at" and "60 s ahead" in msg["msg"]
    assert api.get("/api/hits").json() == []
    assert_rate_kept(api, before)


def test_a_hit_burst_from_threads_is_bounded(api):
    before = settle(api)
    codes: list[int] = []
    lock = threading.Lock()

    def burst() -> None:
        with httpx.Client(base_url=str(api.base_url), timeout=20.0) as c:
            for _ in range(150):
                code = c.post("/api/hits", json={"link": WRIST, "mode": "pulse"}).status_code
                with lock:
                    codes.append(code)

    threads = [threading.Thread(target=burst) for _ in range(4)]
    for t in threads:
        t.start()
    during = settle(api, 1.0)
    for t in threads:
        t.join()
    assert during / before > 0.7, f"loop rate fell from {before:.1f} to {during:.1f} Hz"
    assert codes.count(200) >= 1 and codes.count(429) > 0, sorted(set(codes))
    assert set(codes) <= {200, 429}
    assert len(api.get("/api/hits").json()) == codes.count(200)
    assert_rate_kept(api, before)


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"window": 8192}, "window"),
        ({"hampel_window": 31, "window": 250}, "window"),  # 250 × 31 > the work limit
        ({"hampel_window": 33, "window": 100}, "hampel_window"),
        ({"window": 10**400}, "window"),
        ({"window": "20"}, "window"),
        ({"window": True}, "window"),
        ({"scale": [1, "2", 3]}, "scale"),
        ({"dt": 0.004}, "dt"),
    ],
)
def test_costly_or_coerced_settings_are_refused(api, body, field):
    cfg = api.get("/api/config").json()
    r = api.put("/api/config", json=body)
    assert r.status_code == 422, r.text
    assert field in json.dumps(r.json()["detail"])
    assert len(r.text) < 2000  # no echo of the input
    assert api.get("/api/config").json() == cfg


@pytest.mark.parametrize(
    ("field", "value", "limit"),
    [
        ("window", 10**12, "250"),
        ("residual_median", 11, "9"),
        ("residual_adaptive_guard", 0.2, "0.1"),
        ("residual_adaptive_window", 5.0, "2"),
    ],
)
def test_a_number_out_of_range_is_told_its_settings_range(api, field, value, limit):
    r = api.put("/api/config", json={field: value})
    assert r.status_code == 422, r.text
    (err,) = r.json()["detail"]
    assert err["loc"][-1] == field and limit in err["msg"], err  # not a parser's 2**31
    schema = api.get("/openapi.json").json()["components"]["schemas"]
    assert any(
        s.get("properties", {}).get(field, {}).get("anyOf", [{}])[0].get("maximum") == float(limit)
        or s.get("properties", {}).get(field, {}).get("maximum") == float(limit)
        for s in schema.values()
    )


def test_combined_changes_are_checked_as_a_whole_and_get_put_round_trips(api):
    cfg = api.get("/api/config").json()
    # hampel_window 25 > the old window (20): valid only together with the new window.
    r = api.put("/api/config", json={"window": 30, "hampel_window": 25})
    assert r.status_code == 200, r.text
    assert (r.json()["window"], r.json()["hampel_window"]) == (30, 25)
    # The defaults come back in one call, and a GET body is accepted as a PUT body.
    r = api.put("/api/config", json=cfg)
    assert r.status_code == 200, r.text
    assert r.json() == cfg


def test_a_huge_body_is_refused_before_parsing(api):
    before = settle(api)
    body = b'{"link": "r_arm_wr_p_link", "point": [' + b"1," * 5_000_000 + b"1]}"
    r = api.post("/api/hits", content=body, headers=JSON)
    assert r.status_code == 413 and len(r.text) < 500
    # Streamed without a length: refused once the limit is passed.
    r = api.post("/api/hits", content=iter([body[:50_000], body[50_000:200_000]]), headers=JSON)
    assert r.status_code == 413
    assert api.get("/api/health").status_code == 200
    assert_rate_kept(api, before)


def test_strict_types_in_commands(api):
    assert api.post("/api/planned", json={"joints": ["1"], "duration": 1}).status_code == 422
    assert api.post("/api/planned", json={"joints": [True], "duration": 1}).status_code == 422
    r = api.post("/api/motion", json={"targets": {"head_y": "0.1"}})
    assert r.status_code == 422


def test_requests_without_a_body_refuse_fields_rather_than_ignore_them(api):
    for path in ("/api/stop/clear", "/api/recording/start", "/api/recording/stop"):
        r = api.post(path, json={"dir": "/tmp"})
        assert r.status_code == 422, (path, r.text)
        assert ["body", "dir"] in [d["loc"] for d in r.json()["detail"]], r.json()
    assert api.post("/api/stop/clear", json={}).status_code == 200
    assert api.post("/api/stop/clear").status_code == 200
    assert not api.get("/api/recording").json()["active"]  # nothing was started


def test_a_bad_record_directory_refuses_to_serve(tmp_path):
    taken = tmp_path / "afile"
    taken.write_text("not a directory")
    r = _run_cli("serve", "--headless", "--record", str(taken))
    assert r.returncode == 2, r.stderr
    assert "--record" in r.stderr and str(taken) in r.stderr and "Traceback" not in r.stderr


def test_cross_site_requests_are_refused(api, server):
    evil = {"Origin": "http://evil.example", "content-type": "text/plain"}
    r = api.post("/api/stop/clear", headers=evil, content=b"")
    assert r.status_code == 403 and "evil.example" in r.json()["detail"]
    r = api.post("/api/stop/clear", headers={"Sec-Fetch-Site": "cross-site"})
    assert r.status_code == 403
    # A simple request without Origin but with a text/plain body: not JSON, refused.
    r = api.post("/api/hits", headers={"content-type": "text/plain"}, content=b'{"link": "x"}')
    assert r.status_code == 415
    # DNS rebinding: a page served under another name reaches us with its own Host.
    r = api.get("/api/health", headers={"Host": "evil.example:8000"})
    assert r.status_code == 421
    # Same-origin pages and scripts (no Origin) still work.
    port = server.url.rsplit(":", 1)[1]
    ok = {"Origin": f"http://127.0.0.1:{port}"}
    assert api.post("/api/stop/clear", headers=ok).status_code == 200
    assert api.post("/api/stop/clear").status_code == 200


def test_stream_refuses_foreign_origin(server):
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    url = server.url.replace("http://", "ws://") + "/api/stream"
    with pytest.raises(InvalidStatus):
        connect(url, origin="http://evil.example", open_timeout=10).close()
    with connect(url, open_timeout=10) as ws:
        assert json.loads(ws.recv(timeout=10))["joints"]


def test_openapi_documents_errors_security_and_models(api):
    doc = api.get("/openapi.json").json()
    schemes = doc["components"]["securitySchemes"]
    assert {s["type"] for s in schemes.values()} >= {"http", "apiKey"}
    hits = doc["paths"]["/api/hits"]["post"]
    assert {"401", "409", "422", "429", "503"} <= set(hits["responses"])
    assert hits.get("security")
    for path in ("/api/health", "/api/state", "/api/events", "/api/config", "/api/hits"):
        schema = doc["paths"][path]["get"]["responses"]["200"]["content"]["application/json"]
        assert schema.get("schema"), path
    cfg = doc["components"]["schemas"]["ConfigUpdate"]["properties"]
    assert "rad" in json.dumps(cfg["floor"]) and "window" in cfg
    # Every detector setting says what it is, the residual's (`#:` comments) included.
    undocumented = [k for k, v in cfg.items() if not v.get("description")]
    assert undocumented == [], undocumented
    assert "adaptive residual limit" in cfg["residual_adaptive"]["description"]


def _stalled_stream_client(url: str) -> socket.socket:
    """A WebSocket client that upgrades and then never reads (small receive buffer)."""
    host, port = url.removeprefix("http://").split(":")
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.connect((host, int(port)))
    s.sendall(
        (
            f"GET /api/stream HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
            "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
            "Sec-WebSocket-Version: 13\r\n\r\n"
        ).encode()
    )
    return s


def test_shutdown_with_a_stalled_client_is_quick():
    srv = ServerProcess("--headless", "--fast").start()
    stalled = _stalled_stream_client(srv.url)
    try:
        wait_for(lambda: httpx.get(srv.url + "/api/health").json()["stream_dropped"] > 0)
        t0 = time.monotonic()
        code = srv.stop(timeout=30)
        took = time.monotonic() - t0
    finally:
        stalled.close()
        srv.stop(timeout=5)
    assert code == 0, "\n".join(srv.lines[-20:])
    assert took < 10, f"shutdown took {took:.1f} s"
    assert "jointguard: stopped" in srv.lines


def test_a_second_signal_exits_at_once_without_traceback():
    srv = ServerProcess("--headless", "--fast").start()
    stalled = _stalled_stream_client(srv.url)
    try:
        wait_for(lambda: httpx.get(srv.url + "/api/health").json()["stream_dropped"] > 0)
        proc = srv._proc
        assert proc is not None
        proc.terminate()
        time.sleep(0.3)
        if proc.poll() is None:
            proc.terminate()
        proc.wait(10)
    finally:
        stalled.close()
        srv.stop(timeout=5)
    out = "\n".join(srv.lines)
    assert "Traceback" not in out


def _run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    script = Path(sys.executable).with_name("jointguard")
    return subprocess.run(
        [str(script), *args], capture_output=True, text=True, timeout=60, check=False
    )


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("[detector]\nwindow = 8192\n", ["[detector]", "window", "250"]),
        ('[detector]\nwindow = "20"\n', ["[detector]", "window"]),
        ("[detector]\nwindw = 20\n", ["[detector]", "windw"]),
        ('[app]\nport = "80"\n', ["[app]", "port"]),
        ("[app]\nheadless = 1\n", ["[app]", "headless"]),
        ("[sensors]\nx = 1\n", ["sensors"]),
        ("detector = 3\n", ["detector", "table"]),
        ("[events]\nquiet = -1\n", ["[events]", "quiet"]),
    ],
)
def test_bad_config_files_name_file_table_and_key(tmp_path, text, words):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    r = _run_cli("serve", "--headless", "--config", str(path))
    assert r.returncode == 2, r.stderr
    assert str(path) in r.stderr and "Traceback" not in r.stderr
    for w in words:
        assert w in r.stderr, (w, r.stderr)


def test_config_directory_token_file_and_version(tmp_path):
    r = _run_cli("serve", "--headless", "--config", str(tmp_path))
    assert r.returncode == 2 and "is a directory" in r.stderr
    r = _run_cli("serve", "--headless", "--token-file", str(tmp_path / "missing"))
    assert r.returncode == 2 and "token file" in r.stderr
    r = _run_cli("--version")
    assert r.returncode == 0 and r.stdout.startswith("jointguard ")


def test_token_from_file_is_enforced_and_guessing_is_slowed(tmp_path):
    token = tmp_path / "token"
    token.write_text("s3cret\n")
    with ServerProcess("--headless", "--fast", "--token-file", str(token)) as srv:
        assert "s3cret" not in " ".join(srv.args)
        with httpx.Client(base_url=srv.url, timeout=30) as c:
            assert c.post("/api/stop/clear").status_code == 401
            ok = c.post("/api/stop/clear", headers={"Authorization": "Bearer s3cret"})
            assert ok.status_code == 200
            times = []
            for i in range(9):
                t0 = time.monotonic()
                r = c.post("/api/stop/clear", headers={"Authorization": f"Bearer guess{i}"})
                times.append(time.monotonic() - t0)
                assert r.status_code == 401
            # The first guesses are answered at once, later ones wait 0.25 s, 0.5 s, 1 s, 2 s.
            assert sum(times[-3:]) >= 3.0, times


def test_the_3d_view_refuses_sockets_from_foreign_pages():
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    with ServerProcess("--fast", "--viser-port", "0") as srv:
        assert srv.view_url
        url = srv.view_url.replace("http://", "ws://")
        with pytest.raises(InvalidStatus) as e:
            connect(url, origin="http://evil.example", open_timeout=20).close()
        assert e.value.response.status_code == 403
        # Its own page (and a script without Origin) still get the socket.
        connect(url, origin=srv.view_url, open_timeout=20).close()
        connect(url, open_timeout=20).close()


def test_stream_clients_are_capped():
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    with ServerProcess("--headless", "--fast", env={}) as srv:
        url = srv.url.replace("http://", "ws://") + "/api/stream?every=50"
        cap = 32
        clients = [connect(url, open_timeout=20) for _ in range(cap)]
        try:
            with pytest.raises(InvalidStatus) as e:
                connect(url, open_timeout=20).close()
            assert e.value.response.status_code == 503  # try again later, saying why
            assert "stream clients" in json.loads(e.value.response.body)["detail"]
            clients.pop().close()
            wait_for(
                lambda: httpx.get(srv.url + "/api/health").json()["stream_clients"] < cap,
                timeout=20,
            )
            with connect(url, open_timeout=20) as again:
                assert json.loads(again.recv(timeout=10))["joints"]
        finally:
            for c in clients:
                c.close()
