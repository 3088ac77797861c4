"""The HTTP API against a real `jointguard serve --headless --fast` (real MuJoCo, real detector).

One server for the module; tests that change settings put them back.
"""

from __future__ import annotations

import asyncio
import json
from typing import Any

import httpx
import pytest
from polling import wait_for
from websockets.asyncio.client import connect as ws_connect
from websockets.sync.client import connect as ws_connect_sync

from app.testing import ServerProcess

pytestmark = pytest.mark.slow

WRIST = "r_arm_wr_p_link"
STATE_KEYS = {"t", "ready", "joints"}
JOINT_KEYS = {
    "id",
    "name",
    "position",
    "velocity",
    "torque",
    "desired",
    "values",
    "thresholds",
    "conditions",
    "collision",
    "fault",
    "ranges",
    "excess_torque",
}


@pytest.fixture(scope="module")
def server():
    with ServerProcess("--headless", "--fast", "--seed", "3") as srv:
        yield srv


@pytest.fixture(scope="module")
def api(server):
    with httpx.Client(base_url=server.url, timeout=10.0) as c:
        yield c


@pytest.fixture(scope="module")
def robot(api):
    return api.get("/api/robot").json()


def session_t(api: httpx.Client) -> float:
    return api.get("/api/health").json()["t"]


# -- reads -------------------------------------------------------------------------------------


def test_health_reports_a_running_sim(api):
    h = api.get("/api/health").json()
    assert h["status"] == "ok" and h["source"] == "sim"
    assert h["cycle_hz"] > 0 and h["compute_ms"]["p99"] >= h["compute_ms"]["median"] > 0
    # `serve` froze its start-up heap: a collection never traverses it (app.health).
    assert h["gc"]["frozen"] > 10_000 and h["gc"]["collections"] >= 0
    t0 = h["t"]
    assert wait_for(lambda: session_t(api) > t0 + 0.5)


def test_robot_has_the_29_joints(robot):
    joints = robot["joints"]
    assert len(joints) == 29
    assert sorted(j["id"] for j in joints) == list(range(1, 30))
    assert len({j["name"] for j in joints}) == 29
    by_id = {j["id"]: j for j in joints}
    assert by_id[13]["name"] == "r_arm_wr_p" and by_id[13]["link"] == WRIST
    assert by_id[13]["servo"] and by_id[29]["name"] == "head_p"
    for j in joints:
        assert j["limits"]["lower"] < j["limits"]["upper"]
        assert j["link"] in robot["links"]
    assert set(robot["chains"]["right_arm"]) == {by_id[i]["name"] for i in (1, 3, 5, 7, 9, 11, 13)}


def test_state_object_has_the_interface_fields(api):
    s = api.get("/api/state").json()
    assert STATE_KEYS <= set(s) and isinstance(s["ready"], bool)
    assert len(s["joints"]) == 29
    for j in s["joints"]:
        assert JOINT_KEYS <= set(j)
        assert len(j["values"]) == len(j["thresholds"]) == len(j["conditions"]) == 3
        assert len(j["ranges"]) == 3
        assert all(isinstance(b, bool) for b in j["conditions"])
        assert isinstance(j["collision"], bool) and isinstance(j["fault"], bool)
    later = wait_for(lambda: (x := api.get("/api/state").json())["t"] > s["t"] and x)
    assert later["ready"] and later["cycle"] > s["cycle"]


# -- hits and events ---------------------------------------------------------------------------


def _matched_event(api, hit_id: int) -> tuple[dict, dict] | None:
    hits = {h["hit_id"]: h for h in api.get("/api/hits").json()}
    hit = hits.get(hit_id)
    if hit is None or hit["t_contact"] is None:
        return None
    evs = [e for e in api.get("/api/events").json() if e["hit_id"] == hit_id]
    return (hit, evs[0]) if evs else None


def hit_when_quiet(api: httpx.Client, **body: Any) -> int:
    """Hit once no event is open, so that the hit's flags start their own event (the paper
    preset has false alarms in idle: an event open at the hit would already hold them)."""
    wait_for(lambda: all(e["t_end"] is not None for e in api.get("/api/events").json()), every=0)
    r = api.post("/api/hits", json={"link": WRIST, "intensity": "hard", **body})
    assert r.status_code == 200, r.text
    return r.json()["hit_id"]


def test_hard_wrist_hit_gives_a_right_arm_event_matched_to_it(api, robot):
    right_arm = {j["id"] for j in robot["joints"] if j["chain"] == "right_arm"}
    hit_id = hit_when_quiet(api)
    hit, ev = wait_for(lambda: _matched_event(api, hit_id))
    assert hit["link"] == WRIST and hit["peak_force"] > 0 and hit["impulse"] > 0
    t_contact = hit["t_contact"]
    after = [j["t_first"] - t_contact for j in ev["joints"] if j["id"] in right_arm]
    assert any(0 <= d <= 0.5 for d in after), (t_contact, ev)
    # `since` keeps the event and drops older, closed ones
    since = api.get("/api/events", params={"since": t_contact}).json()
    assert ev["event_id"] in {e["event_id"] for e in since}
    assert all(e["t_end"] is None or e["t_end"] >= t_contact for e in since)


def _outcome(api: httpx.Client, hit_id: int) -> dict | None:
    hit = next((h for h in api.get("/api/hits").json() if h["hit_id"] == hit_id), None)
    return hit if hit is not None and hit.get("flagged") is not None else None


def test_hits_say_whether_a_joint_flagged_them(api):
    felt = hit_when_quiet(api)
    hit = wait_for(lambda: _outcome(api, felt))
    assert hit["flagged"] is True
    assert hit["event_id"] in {e["event_id"] for e in api.get("/api/events").json()}
    # A frontal chest hit: no moment about the torso yaw, the only joint that carries the
    # chest of the mounted robot (docs/detector.md). After its matching window: unflagged.
    # Landed once the wrist's event has closed: a hit while any event is open counts as
    # felt by it (`app.events`), which made this test fail now and then.
    chest_id = hit_when_quiet(api, link="chest_link", direction=[-1.0, 0.0, 0.0])
    chest = wait_for(lambda: _outcome(api, chest_id))
    assert chest["flagged"] is False and chest["event_id"] is None
    assert chest["t_contact"] is not None and chest["peak_force"] > 100


def test_hold_policy_holds_the_hit_chain(api, robot):
    right_arm = {j["name"] for j in robot["joints"] if j["chain"] == "right_arm"}
    assert api.put("/api/config", json={"hold_time": 30.0}).status_code == 200
    try:
        hit_when_quiet(api)
        state = wait_for(
            lambda: right_arm <= set((s := api.get("/api/state").json())["held"]) and s
        )
        held = [j for j in state["joints"] if j["held"]]
        assert {j["name"] for j in held} == set(state["held"])
    finally:
        assert api.put("/api/config", json={"hold_time": 1.0}).status_code == 200


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"link": "nose_link"}, "link"),
        ({"link": WRIST, "intensity": "enormous"}, "intensity"),
        ({"link": WRIST, "speed": -2}, "speed"),
        ({"link": WRIST, "point": [0.1, 0.2]}, "point"),
        ({"link": WRIST, "colour": "red"}, "colour"),
        ({}, "link"),
    ],
)
def test_bad_hits_are_refused_naming_the_field(api, body, field):
    before = len(api.get("/api/hits").json())
    r = api.post("/api/hits", json=body)
    assert r.status_code == 422
    locs = [e["loc"] for e in r.json()["detail"]]
    assert any(field in loc for loc in locs), r.text
    assert len(api.get("/api/hits").json()) == before
    assert api.get("/api/health").json()["status"] == "ok"


def test_refusals_say_what_is_wrong_where(api):
    """Error details a script (or a person) can act on: the range that applies, the field
    as sent, where broken JSON broke, a pointer to the known links."""
    r = api.post("/api/hits", json={"link": WRIST, "speed": -3})
    assert r.status_code == 422 and "0.001" in r.text  # the real bound, not "> 0"
    r = api.post("/api/hits", json={"link": "nose_link"})
    assert r.status_code == 422 and "GET /api/robot" in r.json()["detail"][0]["msg"]
    r = api.post("/api/motion", json={"targets": {"nojoint": 0.1}})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "targets", "nojoint"]
    json_type = {"content-type": "application/json"}
    r = api.post("/api/hits", content=b'{"link": "r_arm_wr_p_link", ', headers=json_type)
    assert r.status_code == 422
    (err,) = r.json()["detail"]
    assert err["loc"] == ["body"] and "at character" in err["msg"], err
    assert api.get("/api/health").json()["status"] == "ok"


def test_planned_contact_is_reported_and_not_held(api):
    t_decl = session_t(api)
    r = api.post("/api/planned", json={"joints": list(range(1, 30)), "duration": 8.0})
    assert r.status_code == 200, r.text
    t_end = r.json()["t_end"]
    assert t_end == pytest.approx(r.json()["t_start"] + 8.0)
    # Let flags from before the declaration clear (their event closes, their holds end).
    wait_for(lambda: not api.get("/api/state").json()["held"])
    hit_id = hit_when_quiet(api)
    _, ev = wait_for(lambda: _matched_event(api, hit_id))
    assert ev["t_start"] >= t_decl
    assert ev["planned"] and all(j["planned"] for j in ev["joints"])
    assert not api.get("/api/state").json()["held"]
    wait_for(lambda: session_t(api) > t_end + 0.5)  # later tests see no planned contact


def test_bad_planned_contact_names_the_joint(api):
    r = api.post("/api/planned", json={"joints": [13, 99], "duration": 1.0})
    assert r.status_code == 422 and "99" in r.text
    assert r.json()["detail"][0]["loc"] == ["body", "joints", 1]  # as FastAPI spells it
    r = api.post("/api/planned", json={"joints": [13, 11, 13], "duration": 1.0})
    assert r.status_code == 422, r.text
    (err,) = r.json()["detail"]
    assert err["loc"] == ["body", "joints", 2] and "listed twice (joints[0])" in err["msg"]
    assert api.post("/api/planned", json={"joints": [13], "duration": -1}).status_code == 422


# -- settings ----------------------------------------------------------------------------------


def test_setting_applies_live(api):
    before = api.get("/api/config").json()
    assert before["window"] == 20 and before["policy"] == "hold"
    r = api.put("/api/config", json={"n_sigmas": 2.5, "fusion": "majority"})
    assert r.status_code == 200 and r.json()["n_sigmas"] == 2.5
    try:
        now = api.get("/api/config").json()
        assert (now["n_sigmas"], now["fusion"]) == (2.5, "majority")
        assert {k: v for k, v in now.items() if k not in ("n_sigmas", "fusion")} == {
            k: v for k, v in before.items() if k not in ("n_sigmas", "fusion")
        }
    finally:
        api.put("/api/config", json={"n_sigmas": before["n_sigmas"], "fusion": before["fusion"]})


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"window": 2}, "window"),
        ({"hampel_window": 4}, "hampel_window"),
        ({"window": 30, "hampel_window": 31}, "hampel_window"),
        ({"fusion": "some"}, "fusion"),
        ({"residual_torque": "current"}, "residual_torque"),
        ({"residual_gate": None}, "residual_gate"),  # the servo law's torque needs it
        ({"n_sigmas": -1}, "n_sigmas"),
        ({"scale": [1, 1]}, "scale"),
        ({"policy": "freeze"}, "policy"),
        ({"dt": 0.01}, "dt"),
        ({"windw": 30}, "windw"),
        ({"window": None}, "window"),
    ],
)
def test_invalid_settings_get_422_and_change_nothing(api, body, field):
    before = api.get("/api/config").json()
    r = api.put("/api/config", json=body)
    assert r.status_code == 422, r.text
    assert any(field in e["loc"] for e in r.json()["detail"]), r.text
    assert api.get("/api/config").json() == before
    t = session_t(api)
    assert wait_for(lambda: session_t(api) > t)  # the monitor keeps running


def test_stop_policy_latches_until_cleared(api):
    assert api.put("/api/config", json={"policy": "stop"}).status_code == 200
    try:
        api.post("/api/hits", json={"link": WRIST, "intensity": "hard"})
        s = wait_for(lambda: (x := api.get("/api/state").json())["stop_latched"] and x)
        assert len(s["held"]) == 29
        r = api.post("/api/stop/clear")
        assert r.status_code == 200 and r.json()["cleared"] is True
    finally:
        assert api.put("/api/config", json={"policy": "hold"}).status_code == 200
        api.post("/api/stop/clear")
    # With `hold` nothing re-latches: the stop stays cleared.
    t = session_t(api)
    wait_for(lambda: session_t(api) > t + 1.0)
    assert not api.get("/api/state").json()["stop_latched"]
    assert not api.get("/api/health").json()["stop_latched"]


# -- teleoperation -----------------------------------------------------------------------------


def test_motion_and_targets(api):
    # `monitor`: a false alarm must not hold the head while it is being moved
    assert api.put("/api/config", json={"policy": "monitor"}).status_code == 200
    assert api.post("/api/motion", json={"name": "head_sweep"}).status_code == 200
    r = api.post("/api/motion", json={"name": "moonwalk"})
    assert r.status_code == 422 and "moonwalk" in r.text
    r = api.post("/api/motion", json={"targets": {"head_y": 9.0}})
    assert r.status_code == 422 and "head_y" in r.text
    r = api.post("/api/motion", json={"targets": {"neck": 0.1}})
    assert r.status_code == 422 and "neck" in r.text
    assert api.post("/api/motion", json={"name": "idle", "targets": {}}).status_code == 422
    assert api.post("/api/motion", json={"targets": {"head_y": 0.3}}).status_code == 200

    def head_at_target():
        j = next(j for j in api.get("/api/state").json()["joints"] if j["name"] == "head_y")
        return abs(j["desired"] - 0.3) < 1e-3 and abs(j["position"] - 0.3) < 0.05

    try:
        wait_for(head_at_target)
    finally:
        assert api.post("/api/motion", json={"name": "idle"}).status_code == 200
        assert api.put("/api/config", json={"policy": "hold"}).status_code == 200


def test_recording_endpoints_exist(api):
    # Not recording here (no --record): a stop is refused; recording itself is tested in
    # tests/test_recordings_api.py (it writes files, this shared server must not).
    assert api.get("/api/recording").json()["active"] is False
    r = api.post("/api/recording/stop")
    assert r.status_code == 409 and "not recording" in r.json()["detail"]
    assert isinstance(api.get("/api/recordings").json(), list)
    assert api.get("/api/recordings/no-such-file.mcap").status_code == 404


def test_openapi_lists_the_interface(api):
    paths = api.get("/openapi.json").json()["paths"]
    for p in ("/api/health", "/api/robot", "/api/state", "/api/config", "/api/hits"):
        assert p in paths
    assert {"get", "put"} <= set(paths["/api/config"])


# -- stream ------------------------------------------------------------------------------------


def _ws_url(server, every: int = 1) -> str:
    return server.url.replace("http://", "ws://") + f"/api/stream?every={every}"


def test_stream_delivers_state_per_cycle(server):
    with ws_connect_sync(_ws_url(server), open_timeout=10) as ws:
        msgs = [json.loads(ws.recv(timeout=10)) for _ in range(30)]
    cycles = [m["cycle"] for m in msgs]
    assert cycles == sorted(set(cycles))  # strictly increasing
    assert all(b > a for a, b in zip([m["t"] for m in msgs], [m["t"] for m in msgs[1:]]))
    for m in msgs:
        assert STATE_KEYS <= set(m) and len(m["joints"]) == 29
        assert JOINT_KEYS <= set(m["joints"][0])


def test_stream_every_n(server):
    with ws_connect_sync(_ws_url(server, every=7), open_timeout=10) as ws:
        cycles = [json.loads(ws.recv(timeout=10))["cycle"] for _ in range(15)]
    assert all(c % 7 == 0 for c in cycles) and cycles == sorted(set(cycles))


@pytest.mark.parametrize("every", ["0", "-1", "abc", "100001", "1e3", ""])
def test_stream_rejects_a_bad_every_naming_it(server, every):
    from websockets.exceptions import InvalidStatus

    url = server.url.replace("http://", "ws://") + f"/api/stream?every={every}"
    with pytest.raises(InvalidStatus) as e:
        ws_connect_sync(url, open_timeout=10).close()
    # Not a bare 403, which reads like an Origin refusal: a 422 that names the parameter.
    assert e.value.response.status_code == 422
    detail = json.loads(e.value.response.body)["detail"]
    assert detail[0]["loc"] == ["query", "every"] and "1 to 100000" in detail[0]["msg"]


def test_two_stream_clients_at_once(server):
    async def client(every: int) -> list[dict]:
        async with ws_connect(_ws_url(server, every), open_timeout=10, max_queue=None) as ws:
            return [json.loads(await asyncio.wait_for(ws.recv(), 10)) for _ in range(40)]

    async def both():
        return await asyncio.gather(client(1), client(2))

    a, b = asyncio.run(both())
    ca, cb = [m["cycle"] for m in a], [m["cycle"] for m in b]
    assert ca == sorted(set(ca)) and cb == sorted(set(cb))
    assert all(c % 2 == 0 for c in cb)
    assert max(ca[0], cb[0]) < min(ca[-1], cb[-1])  # they were served at the same time


def test_a_stalled_client_neither_blocks_the_loop_nor_others(server, api):
    def health():
        return api.get("/api/health").json()

    with ws_connect_sync(_ws_url(server), open_timeout=10, max_queue=1, close_timeout=1) as stalled:
        stalled.recv(timeout=10)
        h0 = health()
        with ws_connect_sync(_ws_url(server), open_timeout=10) as live:
            got = [json.loads(live.recv(timeout=10))["cycle"] for _ in range(50)]
        assert got == sorted(set(got))
        # Once the socket buffers are full, the server drops the stalled client's oldest
        # cycles: the loop runs on, and so does everyone else.
        h1 = wait_for(lambda: (h := health())["stream_dropped"] > h0["stream_dropped"] and h)
        assert h1["stream_clients"] >= 1
        # Still stalled, still dropping (the kernel may first grow the socket's buffers).
        h2 = wait_for(lambda: (h := health())["stream_dropped"] > h1["stream_dropped"] and h)
        assert h2["stream_clients"] >= 1
        with ws_connect_sync(_ws_url(server), open_timeout=10) as live:
            assert json.loads(live.recv(timeout=10))["cycle"] >= h2["cycles"] - 1
