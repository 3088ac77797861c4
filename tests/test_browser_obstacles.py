"""Obstacles from the 3D view in a real browser: Playwright driving Debian's Chromium
(software WebGL) against a real `jointguard serve --token ...` (real time, not `--fast`:
the software renderer then has a core to itself).

One server and one page for the module. A read-only viewer sees obstacles but gets no
gizmo; once unlocked, the operator places an obstacle with the panel's form, drags it
with the transform gizmo (a real mouse drag on the gizmo's arrow, found by projecting its
world position through the view's deterministic start camera), and deletes it; every step
is checked on the server (GET /api/obstacles). Refusals (a full pool, a zero size) must
show in the page and change nothing. A wave into a hand stand-in under `monitor` must list
the contact over its limit and put a marker in the scene.
"""

from __future__ import annotations

import threading

import httpx
import numpy as np
import playwright.sync_api as playwright_api
import pytest
from chromium_check import require_chromium
from polling import wait_for
from test_browser_view import dismiss_notifications

from app.testing import ServerProcess, launch_chromium
from sim.obstacles import MAX_OBSTACLES
from web.panels.obstacles import DEFAULT_POSITION, gizmo_scale

pytestmark = [pytest.mark.browser, pytest.mark.slow]

# Fewer pixels: SwiftShader renders on the CPU, and every Playwright action waits for frames.
VIEWPORT = {"width": 760, "height": 560}
# Right of the robot's right hand at the start pose (drawn left of the robot, clear of the
# control panel): the form's default position with y typed; the drag moves it along +y.
PLACE = (DEFAULT_POSITION[0], -0.75, DEFAULT_POSITION[2])
DRAG_Y = 0.25  # m the test drags the obstacle along +y
# In the wave's outward swing (tests/test_obstacles_session.py): a clamping contact.
IN_PATH = (-0.02, -0.53, 1.49)
TOKEN = "browser-obstacles-token"
ON_TOP = "([x, y]) => document.elementFromPoint(x, y)?.tagName"
SCENE_NAMES = "Object.keys((window.__viserSceneTree || {getState: () => ({})}).getState())"


@pytest.fixture(scope="module")
def server():
    require_chromium()
    srv = ServerProcess("--viser-port", "0", "--token", TOKEN)
    # The server starts while the browser launches (the `page` fixture waits for it).
    starting = threading.Thread(target=srv.start, name="server-start", daemon=True)
    starting.start()
    try:
        yield srv, starting
    finally:
        starting.join(timeout=60)
        srv.stop()


@pytest.fixture(scope="module")
def page(server):
    srv, starting = server
    with playwright_api.sync_playwright() as p:
        ctx = launch_chromium(p, VIEWPORT)
        starting.join(timeout=90)
        assert srv.view_url, "serve did not start or print the 3D view URL"
        pg = ctx.new_page()
        pg.set_default_timeout(90_000)  # a shared 2-core machine stalls software rendering
        pg.goto(srv.view_url)
        pg.wait_for_selector("canvas", timeout=60_000)
        pg.get_by_role("tab", name="Obstacles").click()
        yield pg
        ctx.close()


@pytest.fixture(scope="module")
def api(server, page):
    srv, _ = server
    headers = {"Authorization": f"Bearer {TOKEN}"}
    with httpx.Client(base_url=srv.url, timeout=10.0, headers=headers) as c:
        yield c


def _inputs(page, label: str):
    """The input(s) next to a viser label (vector inputs have three)."""
    xpath = f"//label[normalize-space()='{label}']/ancestor::div[.//input][1]//input"
    return page.locator(f"xpath={xpath}")


def _fill(page, label: str, value: float, index: int = 0) -> None:
    """Type `value` into the `index`-th input of `label` (0 for a number; x, y, z: 0, 1, 2)."""
    box = _inputs(page, label).nth(index)
    box.fill(str(value))
    box.press("Tab")


def _choose(page, label: str, option: str) -> None:
    page.get_by_label(label, exact=True).click()
    page.get_by_role("option", name=option, exact=True).click()


def _message(page) -> str:
    msg = page.locator("#jg-obstacle-msg")
    return msg.inner_text() if msg.count() else ""


def _pixel(point) -> tuple[float, float]:
    import sim
    from web.camera import default_camera, project

    cam = default_camera(sim.build_model(sim.SimConfig()))
    xy = project(cam, np.asarray(point, float)[None], VIEWPORT["width"], VIEWPORT["height"])
    return float(xy[0, 0]), float(xy[0, 1])


def test_a_read_only_viewer_sees_obstacles_but_gets_no_gizmo(page, api):
    oid = api.post("/api/obstacles", json={"shape": "box", "size": [0.1] * 3, "position": PLACE})
    oid = oid.json()["id"]
    try:
        menu = page.get_by_label("obstacle", exact=True)
        wait_for(lambda: menu.input_value().startswith(f"#{oid} "), timeout=20, what="the menu")
        assert page.locator(f"#jg-obstacles tr[data-obstacle='{oid}']").count() == 1
        assert page.get_by_role("button", name="Place obstacle").is_disabled()
        page.wait_for_timeout(1000)  # the gizmo would follow the menu's update at once
        assert "/obstacle_gizmo" not in page.evaluate(SCENE_NAMES)
    finally:
        api.delete(f"/api/obstacles/{oid}")
    label = "//label[normalize-space()='operator token']"
    page.locator(f"xpath={label}/ancestor::div[.//input][1]//input").first.fill(TOKEN)
    page.get_by_role("button", name="Unlock controls").click()
    place = page.get_by_role("button", name="Place obstacle")
    wait_for(lambda: place.is_enabled(), timeout=20, what="the unlocked controls")


def test_place_drag_and_delete_an_obstacle_from_the_page(page, api):
    wait_for(lambda: api.get("/api/obstacles").json() == [], timeout=10)
    _fill(page, "box edges x, y, z (m)", 0.12)
    _choose(page, "body region", "lower arm / wrist")  # the labels of sim.obstacles.REGIONS
    _fill(page, "position (m, world)", PLACE[1], index=1)
    page.get_by_role("button", name="Place obstacle").click()
    (ob,) = wait_for(lambda: api.get("/api/obstacles").json(), timeout=20, what="the obstacle")
    assert (ob["shape"], ob["size"], ob["region"], ob["mount"]) == (
        "box",
        [0.12, 0.1, 0.1],
        "lower_arm",
        "fixed",
    )
    assert ob["position"] == pytest.approx(PLACE, abs=1e-6)
    wait_for(lambda: f"Placed #{ob['id']}" in _message(page), timeout=20, what="'Placed'")
    # The new obstacle is selected, and this client's gizmo sits on it.
    wait_for(lambda: "/obstacle_gizmo" in page.evaluate(SCENE_NAMES), timeout=20, what="the gizmo")

    # Drag the gizmo's +y arrow (green) with the mouse, towards the robot.
    box = page.locator("canvas").first.bounding_box()
    grab = 0.75 * gizmo_scale(ob)
    x0, y0 = _pixel(np.add(PLACE, (0.0, grab, 0.0)))
    x1, y1 = _pixel(np.add(PLACE, (0.0, grab + DRAG_Y, 0.0)))
    at = [box["x"] + x0, box["y"] + y0]
    if page.evaluate(ON_TOP, at) != "CANVAS":  # a toast over the arrow: close them first
        dismiss_notifications(page)
    assert page.evaluate(ON_TOP, at) == "CANVAS"
    page.mouse.move(box["x"] + x0, box["y"] + y0)
    page.mouse.down()
    for f in (0.25, 0.5, 0.75, 1.0):  # in steps, as a hand drags (each waits for a frame)
        page.mouse.move(box["x"] + x0 + f * (x1 - x0), box["y"] + y0 + f * (y1 - y0))
    page.mouse.up()

    def moved():
        (now,) = api.get("/api/obstacles").json()
        return now if now["position"][1] > PLACE[1] + 0.1 else None

    now = wait_for(moved, timeout=20, what="the dragged pose in GET /api/obstacles")
    assert now["position"][1] == pytest.approx(PLACE[1] + DRAG_Y, abs=0.08)
    # Along the arrow only: x and z stay where they were.
    assert now["position"][0] == pytest.approx(PLACE[0], abs=0.02)
    assert now["position"][2] == pytest.approx(PLACE[2], abs=0.02)
    wait_for(lambda: f"Moved #{ob['id']}" in _message(page), timeout=20, what="'Moved'")

    page.get_by_role("button", name="Delete obstacle").click()
    wait_for(lambda: api.get("/api/obstacles").json() == [], timeout=20, what="deleted")
    wait_for(
        lambda: "/obstacle_gizmo" not in page.evaluate(SCENE_NAMES),
        timeout=20,
        what="the gizmo gone",
    )


def test_refusals_show_in_the_page_and_change_nothing(page, api):
    # A full pool is the session's refusal (the form's fields are good): shown in the page.
    ids = []
    for i in range(MAX_OBSTACLES):
        r = api.post(
            "/api/obstacles",
            json={"shape": "sphere", "size": [0.05], "position": [-1.0, -1.4 + 0.3 * i, 0.3]},
        )
        assert r.status_code == 200, r.text
        ids.append(r.json()["id"])
    try:
        page.get_by_role("button", name="Place obstacle").click()
        wait_for(lambda: f"all {MAX_OBSTACLES}" in _message(page), timeout=20, what="pool full")
        assert sorted(o["id"] for o in api.get("/api/obstacles").json()) == sorted(ids)
    finally:
        for oid in ids:
            api.delete(f"/api/obstacles/{oid}")

    # A bad field is the form's refusal, named, before anything reaches the session.
    _fill(page, "box edges x, y, z (m)", 0, index=2)
    page.get_by_role("button", name="Place obstacle").click()
    wait_for(lambda: "size[2]" in _message(page), timeout=20, what="the size refusal")
    assert "refused" in _message(page)
    assert page.get_by_role("alert").filter(has_text="size[2]").count() >= 1
    assert api.get("/api/obstacles").json() == []


def test_a_contact_over_the_limit_is_listed_and_marked(page, api):
    assert api.put("/api/config", json={"policy": "monitor"}).status_code == 200
    spec = {"shape": "sphere", "size": [0.1], "position": list(IN_PATH), "region": "hand"}
    oid = api.post("/api/obstacles", json=spec).json()["id"]
    try:
        assert api.post("/api/motion", json={"name": "wave"}).status_code == 200

        def over():
            cs = [c for c in api.get("/api/contacts").json() if c["obstacle_id"] == oid]
            return [c for c in cs if c["verdict"] == "exceeded"]

        c = wait_for(over, timeout=30, what="a contact over the limit")[0]
        assert c["peak_force"] > c["limit"]
        row = page.locator(f"tr.exceeded[data-contact='{c['contact_id']}']")
        wait_for(lambda: row.count() == 1, timeout=20, what="the contact's row")
        assert "OVER LIMIT" in row.inner_text() and c["link"] in row.inner_text()
        wait_for(
            lambda: f"/contacts/{c['contact_id']}/point" in page.evaluate(SCENE_NAMES),
            timeout=20,
            what="the over-limit marker in the scene",
        )
        status = page.get_by_text("contacts with obstacles ·").first
        wait_for(lambda: "latest over: r_arm_" in status.inner_text(), timeout=20)
        assert " 0 over the limit" not in status.inner_text()
    finally:
        api.post("/api/motion", json={"name": "idle"})
        api.delete(f"/api/obstacles/{oid}")
