"""Recording through a real `jointguard serve --headless --fast --record DIR --token T`:
health shows it, stop/start are token-gated commands (logged in /operator), the list and
the download serve the files, and no name outside the listed recordings is served."""

from __future__ import annotations

import httpx
import pytest
from polling import wait_for

from app.testing import ServerProcess
from recordings import read_recording

pytestmark = pytest.mark.slow

TOKEN = "rec-test-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture(scope="module")
def rec_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("sessions")


@pytest.fixture(scope="module")
def api(rec_dir):
    with ServerProcess("--headless", "--fast", "--token", TOKEN, "--record", str(rec_dir)) as srv:
        assert any(line.startswith("jointguard recording:") for line in srv.lines)
        with httpx.Client(base_url=srv.url, timeout=30.0) as c:
            yield c


def test_record_from_the_start_then_stop_start_list_and_download(api, rec_dir):
    h = api.get("/api/health").json()["recording"]
    assert h["active"] and h["file"].endswith(".mcap") and h["dropped"] == 0
    first = h["file"]
    wait_for(lambda: api.get("/api/recording").json()["bytes"] > 0, what="a first flush")
    assert api.post("/api/recording/stop").status_code == 401  # no token
    r = api.post("/api/recording/stop", headers=AUTH)
    assert r.status_code == 200, r.text
    st = r.json()
    assert not st["active"] and st["complete"] and st["file"] == first and st["duration"] > 0
    again = api.post("/api/recording/stop", headers=AUTH)
    assert again.status_code == 409 and "not recording" in again.json()["detail"]

    r = api.post("/api/recording/start", headers=AUTH)
    assert r.status_code == 200 and r.json()["active"]
    second = r.json()["file"]
    assert second != first
    dup = api.post("/api/recording/start", headers=AUTH)
    assert dup.status_code == 409 and "already recording" in dup.json()["detail"]
    listing = {e["name"]: e for e in api.get("/api/recordings").json()}
    assert listing[second]["active"] and not listing[second]["complete"]
    assert listing[first]["complete"] and listing[first]["duration"] > 0
    assert listing[first]["size"] == (rec_dir / first).stat().st_size
    busy = api.get(f"/api/recordings/{second}")
    assert busy.status_code == 409 and "being recorded" in busy.json()["detail"]
    api.post("/api/recording/stop", headers=AUTH).raise_for_status()

    d = api.get(f"/api/recordings/{first}")
    assert d.status_code == 200 and d.content == (rec_dir / first).read_bytes()
    rec = read_recording(rec_dir / second)
    assert rec.complete and rec.n_cycles > 0
    # The listing's duration is that of the cycles, as the writer and a replay count it (the
    # stop action, stamped after the last cycle, is not part of it).
    listing = {e["name"]: e for e in api.get("/api/recordings").json()}
    assert listing[second]["duration"] == pytest.approx(rec.duration, abs=1e-9)
    assert listing[first]["duration"] == pytest.approx(st["duration"], abs=1e-9)
    ops = [(o["args"].get("action"), o["ok"], o["sender"].split(":")[0]) for o in rec.operator]
    # The refused second start is in the log too, with its error.
    assert ops == [("start", True, "api"), ("start", False, "api"), ("stop", True, "api")]
    assert "already recording" in rec.operator[1]["error"]
    first_ops = read_recording(rec_dir / first).operator
    assert first_ops[0]["sender"] == "cli" and first_ops[-1]["args"] == {"action": "stop"}


@pytest.mark.parametrize(
    ("name", "status"),
    [
        ("nothere.mcap", 404),
        ("..%2F..%2Fetc%2Fpasswd", 404),
        ("%2e%2e%2fsecret.mcap", 404),
        ("..", 404),
        (".hidden.mcap", 422),
        ("a..b.mcap", 422),
        ("notes.txt", 422),
        ("x" * 300 + ".mcap", 422),
    ],
)
def test_download_refuses_anything_but_a_listed_recording(api, rec_dir, name, status):
    (rec_dir.parent / "secret.mcap").write_bytes(b"secret")
    r = api.get(f"/api/recordings/{name}")
    assert r.status_code in (status, 404), r.text
    assert b"secret" not in r.content
    if r.status_code == 422:
        assert "not a recording name" in r.text


def test_sigterm_finishes_the_file(tmp_path):
    srv = ServerProcess("--headless", "--fast", "--record", str(tmp_path)).start()
    try:
        with httpx.Client(base_url=srv.url, timeout=30.0) as c:
            wait_for(lambda: c.get("/api/recording").json()["cycles"] > 100, what="cycles")
            name = c.get("/api/recording").json()["file"]
    finally:
        code = srv.stop()
    assert code == 0
    rec = read_recording(tmp_path / name)
    assert rec.complete and rec.n_cycles > 100
