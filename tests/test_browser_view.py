"""The 3D view in a real browser: Playwright driving Debian's Chromium (software
WebGL) against a real `jointguard serve --fast --token ...`.

One server and one page for the module (SwiftShader draws a few frames per
second, so everything waits for frames instead of sleeping fixed times). To
click a link the test projects its world position, computed with MuJoCo from
the joint positions `GET /api/state` reports, through the view's deterministic
start camera (`web.camera.default_camera`). "The link turns red" is checked on
the screenshot: red pixels where a link of a joint the API flagged for the hit
is drawn.
"""

from __future__ import annotations

import io
import time

import httpx
import mujoco
import numpy as np
import playwright.sync_api as playwright_api
import pytest
from chromium_check import require_chromium
from PIL import Image
from polling import wait_for

from app.testing import ServerProcess, launch_chromium
from sim.robot import detector_calibration

pytestmark = [pytest.mark.browser, pytest.mark.slow]

VIEWPORT = {"width": 900, "height": 640}  # fewer pixels: SwiftShader renders on the CPU
TOKEN = "browser-test-token"
TARGET = "r_arm_sh_p2_link"  # right upper arm: large and unoccluded in the start view
# The simulator's calibration (the monitor's default) keeps the idle robot free of
# flags, so the red seen after the click belongs to the hit; no holds to wait out.
QUIET = {"floor": list(detector_calibration()["floor"]), "policy": "monitor"}


@pytest.fixture(scope="module")
def server():
    require_chromium()
    args = ("--fast", "--viser-port", "0", "--token", TOKEN)
    with ServerProcess(*args) as srv:
        assert srv.view_url, "serve did not print the 3D view URL"
        yield srv


@pytest.fixture(scope="module")
def api(server):
    headers = {"Authorization": f"Bearer {TOKEN}"}
    with httpx.Client(base_url=server.url, timeout=10.0, headers=headers) as c:
        yield c


@pytest.fixture(scope="module")
def page(server):
    with playwright_api.sync_playwright() as p:
        ctx = launch_chromium(p, VIEWPORT)
        pg = ctx.new_page()
        # A shared 2-core machine can stall software rendering for tens of seconds.
        pg.set_default_timeout(90_000)
        pg.goto(server.view_url)
        pg.wait_for_selector("canvas", timeout=60_000)
        yield pg
        ctx.close()


class Scene:
    """World positions of the robot's links now, and their pixels in the start view."""

    def __init__(self, api: httpx.Client, width: float, height: float) -> None:
        import sim
        from web.camera import default_camera

        self.m = sim.build_model(sim.SimConfig())
        self.cam = default_camera(self.m)
        self.size = (width, height)
        self.d = mujoco.MjData(self.m)
        state = api.get("/api/state").json()
        for j in state["joints"]:
            jid = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, j["name"])
            self.d.qpos[self.m.jnt_qposadr[jid]] = j["position"]
        mujoco.mj_kinematics(self.m, self.d)

    def pixel(self, point: np.ndarray) -> np.ndarray:
        from web.camera import project

        return project(self.cam, np.asarray(point)[None], *self.size)[0]

    def link_centre(self, link: str) -> np.ndarray:
        """Centre of the link's largest geom (world frame, m)."""
        b = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, link)
        geoms = [g for g in range(self.m.ngeom) if self.m.geom_bodyid[g] == b]
        g = max(geoms, key=lambda g: float(np.prod(self.m.geom_size[g])))
        return self.d.geom_xpos[g].copy()

    def robot_box(self) -> tuple[int, int, int, int]:
        """Pixel bounding box of the body origins (mallets and obstacle slots excluded)."""
        from web.camera import NOT_ROBOT

        names = [self.m.body(b).name for b in range(self.m.nbody)]
        keep = [b for b, n in enumerate(names) if b and not n.startswith(NOT_ROBOT)]
        px = np.array([self.pixel(self.d.xpos[b]) for b in keep])
        x0, y0 = np.nanmin(px, axis=0)
        x1, y1 = np.nanmax(px, axis=0)
        return int(x0), int(y0), int(x1), int(y1)


def shot(page) -> np.ndarray:
    """The page as an (h, w, 3) uint8 array."""
    return np.asarray(Image.open(io.BytesIO(page.screenshot(timeout=90_000))).convert("RGB"))


def red_fraction(img: np.ndarray, xy: np.ndarray, r: int = 6) -> float:
    """Share of clearly red pixels (the collision colour, shaded) around `xy`."""
    x, y = int(xy[0]), int(xy[1])
    patch = img[max(y - r, 0) : y + r + 1, max(x - r, 0) : x + r + 1].astype(int)
    # The collision colour (220, 0, 0) renders lighter under viser's lights (~230, 110, 120);
    # orange (condition), brown (mallet) and purple (fault) fail the channel gaps.
    r, g, b = patch[..., 0], patch[..., 1], patch[..., 2]
    red = (r > 150) & (r - g > 80) & (r - b > 70)
    return float(red.mean()) if red.size else 0.0


def test_page_loads_and_draws_the_robot(page, api):
    # The panel label and the token prompt of a read-only viewer (a token is set).
    page.get_by_text("jointguard").first.wait_for(state="visible", timeout=60_000)
    page.get_by_text("operator token").first.wait_for(state="visible", timeout=60_000)
    scene = Scene(api, VIEWPORT["width"], VIEWPORT["height"])
    x0, y0, x1, y1 = scene.robot_box()
    assert 0 <= x0 < x1 <= VIEWPORT["width"] and 0 <= y0 < y1 <= VIEWPORT["height"]

    def drawn():
        img = shot(page)[y0 : y1 + 1, x0 : x1 + 1].astype(int)
        # The background is white with thin grid lines; robot faces are shaded grey.
        solid = (np.abs(img - 255).max(axis=2) > 40).mean()
        return solid > 0.3 and img.std() > 15

    wait_for(drawn, timeout=40, every=0.5, what="the robot drawn in the canvas")


def text_input(page: playwright_api.Page, label: str) -> playwright_api.Locator:
    """The text input labelled `label` (viser's text inputs give their label no `for`, so
    `get_by_label` cannot find them: the input next to the label)."""
    xpath = f"//label[normalize-space()={label!r}]/ancestor::div[.//input][1]//input"
    return page.locator(f"xpath={xpath}").first


def dismiss_notifications(page) -> None:
    """Close every toast (they stack over the top-left of the canvas, where the
    right arm is drawn) and wait until none is left."""
    alerts = page.get_by_role("alert")
    for _ in range(4):
        for i in range(alerts.count()):
            try:
                # A pointer click on a toast's close button stalls in Playwright's
                # hit-target check here; the button's own click handler is enough.
                alerts.nth(i).get_by_role("button").first.dispatch_event("click", timeout=5_000)
            except playwright_api.Error:
                pass  # closed on its own meanwhile
        # The exit transition takes several frames at a few frames per second.
        try:
            wait_for(lambda: alerts.count() == 0, timeout=10, every=0.3)
            return
        except AssertionError:
            continue
    raise AssertionError(f"{alerts.count()} notifications would not close")


def _click_link(page, scene: Scene, link: str) -> None:
    dismiss_notifications(page)
    xy = scene.pixel(scene.link_centre(link))
    box = page.locator("canvas").first.bounding_box()
    page.mouse.click(box["x"] + xy[0], box["y"] + xy[1])


def test_read_only_viewer_cannot_hit(page, api):
    # Every control looks unusable in a read-only view, the recording's too.
    start = page.get_by_role("button", name="Start recording")
    wait_for(lambda: start.is_disabled(), timeout=20, what="Start recording greyed")
    before = len(api.get("/api/hits").json())
    _click_link(page, Scene(api, VIEWPORT["width"], VIEWPORT["height"]), TARGET)
    wait_for(lambda: page.get_by_text("Read-only view").first.is_visible(), timeout=20)
    time.sleep(1.0)
    assert len(api.get("/api/hits").json()) == before


def test_unlock_then_click_hits_the_link_and_it_turns_red(page, api):
    assert api.put("/api/config", json=QUIET).status_code == 200
    # viser's text input has no id for its label: find it next to the label.
    label = "//label[normalize-space()='operator token']"
    page.locator(f"xpath={label}/ancestor::div[.//input][1]//input").first.fill(TOKEN)
    page.get_by_role("button", name="Unlock controls").click()
    wait_for(lambda: page.get_by_text("Unlocked").first.is_visible(), timeout=20)
    start = page.get_by_role("button", name="Start recording")
    wait_for(lambda: start.is_enabled(), timeout=20, what="Start recording offered")
    dismiss_notifications(page)
    # Software WebGL takes seconds per screenshot: keep the marks until cleared so a
    # screenshot can see them (the default 3 s hold can be too short to catch here).
    marks = page.get_by_label("keep collision marks")
    wait_for(lambda: marks.is_enabled(), timeout=20)
    marks.check()
    page.get_by_label("hit intensity").click()
    page.get_by_role("option", name="hard").click()
    page.get_by_role("button", name="Clear marks").click()
    wait_for(lambda: page.get_by_text("marked links · ").first.is_visible(), timeout=20)

    # The controls below the status stay put however long its lists grow.
    clear = page.get_by_role("button", name="Clear marks")
    y_before = clear.bounding_box()["y"]
    scene = Scene(api, VIEWPORT["width"], VIEWPORT["height"])
    before = {h["hit_id"] for h in api.get("/api/hits").json()}
    _click_link(page, scene, TARGET)

    def new_hit():
        return [h for h in api.get("/api/hits").json() if h["hit_id"] not in before]

    (hit,) = wait_for(new_hit, timeout=20, what="the click's hit in GET /api/hits")
    assert hit["link"] == TARGET

    def matched():
        evs = [e for e in api.get("/api/events").json() if e.get("hit_id") == hit["hit_id"]]
        return evs[0] if evs else None

    event = wait_for(matched, timeout=30, what=f"an event matched to hit {hit}")
    robot = {j["id"]: j for j in api.get("/api/robot").json()["joints"]}
    flagged = [robot[j["id"]]["link"] for j in event["joints"]]
    # The view says which links it marks (the same state that colours them) ...
    status = page.get_by_text("marked links · ").first
    wait_for(
        lambda: any(link in status.inner_text() for link in flagged),
        timeout=20,
        what=f"the view marking one of {flagged}",
    )
    assert "marked links · none" not in status.inner_text()
    assert abs(clear.bounding_box()["y"] - y_before) < 1.0
    # ... and they are drawn red where they stand now.
    scene = Scene(api, VIEWPORT["width"], VIEWPORT["height"])
    points = {link: scene.pixel(scene.link_centre(link)) for link in flagged}

    def some_link_red():
        img = shot(page)
        return [link for link, xy in points.items() if red_fraction(img, xy) > 0.3]

    assert wait_for(some_link_red, timeout=30, every=0.1, what=f"red pixels on {flagged}")
    page.get_by_role("button", name="Clear marks").click()
    marks.uncheck()


def test_settings_change_in_the_panel_reaches_the_detector(page, api):
    assert api.get("/api/config").json()["window"] != 30
    page.get_by_role("tab", name="Settings").click()
    field = text_input(page, "threshold window m (samples)")
    field.fill("30")
    field.press("Tab")
    try:
        wait_for(
            lambda: api.get("/api/config").json()["window"] == 30,
            timeout=20,
            what="window = 30 in GET /api/config",
        )
    finally:
        api.put("/api/config", json={"window": 20})


def test_a_refused_setting_is_shown_and_changes_nothing(page, api):
    before = api.get("/api/config").json()
    field = text_input(page, "Hampel window Ws (samples)")
    field.fill("8")  # must be odd
    field.press("Tab")
    wait_for(lambda: page.get_by_text("refused").first.is_visible(), timeout=20, what="the refusal")
    # An earlier test's toast may still be on screen: look at the refusal's own alert.
    refusal = page.get_by_role("alert").filter(has_text="refused").last
    assert "hampel_window" in refusal.inner_text()
    wait_for(lambda: field.input_value() == str(before["hampel_window"]), timeout=20)
    assert api.get("/api/config").json() == before
