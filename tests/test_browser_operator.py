"""The operator's view as a trial supervisor uses it, in a real browser (Playwright +
Debian's Chromium, software WebGL) against a real `jointguard serve --fast`.

One server and one page for the module; everything waits for frames by polling
(SwiftShader draws a few frames per second). Checked on what the page shows: the stop
banner's pixels and text, the plots' tick labels as uPlot draws them (`fillText` on its
canvases, recorded by an init script), the event log's row of a hit, the planned
colour on the robot, a refused setting reverting, and `/docs` with no outside request.
"""

from __future__ import annotations

import re
from urllib.parse import urlparse

import httpx
import numpy as np
import playwright.sync_api as playwright_api
import pytest
from chromium_check import require_chromium
from polling import wait_for
from test_browser_view import Scene, dismiss_notifications, shot, text_input

from app.testing import ServerProcess, launch_chromium
from sim.robot import detector_calibration
from web.panels.status import PANEL_GAP_PX

pytestmark = [pytest.mark.browser, pytest.mark.slow]

VIEWPORT = {"width": 900, "height": 640}  # fewer pixels: SwiftShader renders on the CPU
WRIST = "r_arm_wr_p_link"
QUIET = {"floor": list(detector_calibration()["floor"]), "policy": "monitor"}

# Records the text uPlot draws on its canvases (tick labels are canvas text, not DOM).
RECORD_UPLOT_TEXT = """
(() => {
  window.__jgPlotText = new Set();
  const orig = CanvasRenderingContext2D.prototype.fillText;
  CanvasRenderingContext2D.prototype.fillText = function (text, ...rest) {
    try {
      if (this.canvas && this.canvas.closest && this.canvas.closest('.uplot')) {
        window.__jgPlotText.add(String(text));
      }
    } catch (e) {}
    return orig.call(this, text, ...rest);
  };
})();
"""


# The drawn banner's rectangle (its text changes each second, so the node is replaced).
BANNER_BOX = """
(() => {
  for (const el of document.querySelectorAll("#jg-banner[data-state='stop']")) {
    const r = el.getBoundingClientRect();
    if (r.width > 0 && r.height > 0) return {x: r.x, y: r.y, width: r.width, height: r.height};
  }
  return null;
})()
"""


# viser's toasts (Mantine notifications) shown now, and those over the banner's rectangle.
TOASTS_OVER_BANNER = """
(() => {
  const b = [...document.querySelectorAll("#jg-banner")]
    .map(e => e.getBoundingClientRect()).find(r => r.width > 0);
  const shown = [...document.querySelectorAll(".mantine-Notification-root")]
    .map(e => [e.getBoundingClientRect(), e.innerText.slice(0, 60)])
    .filter(([r]) => r.width > 0 && r.height > 0);
  const over = b ? shown.filter(([r]) => r.left < b.right && r.right > b.left
    && r.top < b.bottom && r.bottom > b.top) : [];
  return {shown: shown.map(x => x[1]), over: over.map(x => x[1])};
})()
"""


# The y-axis tick labels each uPlot chart shows now (viser's `__viserTestpoints` hook).
Y_TICKS = """
(() => Object.values((window.__viserTestpoints || {}).uplots || {})
  .map(x => (x.chart.axes[1]._values || []).map(String)))()
"""


@pytest.fixture(scope="module")
def server():
    require_chromium()
    with ServerProcess("--fast", "--viser-port", "0") as srv:
        assert srv.view_url
        yield srv


@pytest.fixture(scope="module")
def api(server):
    with httpx.Client(base_url=server.url, timeout=10.0) as c:
        assert c.put("/api/config", json=QUIET).status_code == 200
        yield c


@pytest.fixture(scope="module")
def browser_ctx():
    with playwright_api.sync_playwright() as p:
        ctx = launch_chromium(p, VIEWPORT)
        yield ctx
        ctx.close()


@pytest.fixture(scope="module")
def page(server, api, browser_ctx):
    pg = browser_ctx.new_page()
    pg.set_default_timeout(90_000)
    pg.add_init_script(RECORD_UPLOT_TEXT)
    pg.goto(server.view_url)
    pg.wait_for_selector("canvas", timeout=60_000)
    pg.get_by_role("button", name="Clear marks").wait_for(state="visible", timeout=60_000)
    yield pg
    pg.close()


def _t(api) -> float:
    return api.get("/api/health").json()["t"]


def _desired(api) -> np.ndarray:
    return np.array([j["desired"] for j in api.get("/api/state").json()["joints"]])


def _tab(page, name: str) -> None:
    page.get_by_role("tab", name=name).click()


def test_stop_banner_refusal_clear_and_the_pose_holds(page, api):
    robot = {j["name"]: j["id"] for j in api.get("/api/robot").json()["joints"]}
    # Waving (started under `monitor`: a motion's onset trips the paper's thresholds),
    # so that "the pose holds after the clear" means the wave did not resume.
    assert api.post("/api/motion", json={"name": "wave"}).status_code == 200
    t0 = _t(api)
    wait_for(lambda: _t(api) > t0 + 1.0, timeout=30)
    assert api.put("/api/config", json={"policy": "stop"}).status_code == 200
    try:
        assert api.post("/api/hits", json={"link": WRIST, "intensity": "hard"}).status_code == 200
        h = wait_for(lambda: (x := api.get("/api/health").json())["reaction"]["latched"] and x)
        joints = h["reaction"]["stop"]["joints"]
        banner = page.locator("#jg-banner[data-state='stop'] >> visible=true").first
        banner.wait_for(state="visible", timeout=30_000)
        text = banner.inner_text()
        assert "PROTECTIVE STOP" in text and f"{joints[0]} (ID {robot[joints[0]]})" in text
        assert re.search(r"t = \d+\.\d\d s", text) and "event #" in text
        # The banner is drawn across the top of the view: red pixels there.
        box = page.evaluate(BANNER_BOX)
        # Across the 3D view, left of the control panel (which it must not hide).
        assert box and box["x"] <= 1 and box["y"] <= 1
        assert box["width"] >= VIEWPORT["width"] - PANEL_GAP_PX - 1

        def top_red():  # right of the toasts, which stack over the top-left corner
            y0, y1 = int(box["y"]) + 2, int(box["y"] + box["height"]) - 2
            img = shot(page)[y0:y1, 330 : int(box["width"]) - 10]
            r, g, b = (img[..., k].astype(int) for k in range(3))
            return ((r > 170) & (g < 60) & (b < 80)).mean() > 0.5

        wait_for(top_red, timeout=30, every=0.3, what="the red banner's pixels")

        # Latched: a motion is refused, in the API (409 with the reason) and in the page.
        r = api.post("/api/motion", json={"name": "wave"})
        assert r.status_code == 409 and "protective stop" in r.json()["detail"]
        _tab(page, "Control")
        page.get_by_role("button", name="Run this motion").click()
        alert = page.get_by_role("alert").filter(has_text="protective stop")
        alert.first.wait_for(state="visible", timeout=30_000)
        assert "refused" in alert.first.inner_text()
        # No toast covers the banner (they stack over the view's top-left otherwise):
        # neither the refusal nor viser's "software WebGL" notice (SwiftShader here).
        toasts = page.evaluate(TOASTS_OVER_BANNER)
        assert any("refused" in t for t in toasts["shown"]), toasts
        assert toasts["over"] == [], toasts

        # Clear it in the page once the hit is over: one clear is enough (the policy is
        # still `stop`), and the robot keeps its pose instead of resuming a motion.
        wait_for(lambda: not any(e["open"] for e in api.get("/api/events").json()), timeout=20)
        page.get_by_role("button", name="Clear protective stop").click()
        wait_for(lambda: not api.get("/api/health").json()["stop_latched"], timeout=20)
        page.locator("#jg-banner[data-state='cleared'] >> visible=true").first.wait_for()
        first, t1 = _desired(api), _t(api)
        wait_for(lambda: _t(api) > t1 + 1.0, timeout=30)
        assert np.abs(_desired(api) - first).max() < 1e-3  # still holding, no wave
        assert not api.get("/api/health").json()["stop_latched"]
    finally:
        api.put("/api/config", json=QUIET)
        api.post("/api/stop/clear")
        api.post("/api/motion", json={"name": "idle"})


def test_plot_tick_labels_differ_and_carry_units(page, api):
    _tab(page, "Plots")
    page.locator(".uplot").first.wait_for(state="visible", timeout=30_000)
    # A hit gives every chart a signal with a range (so ticks cannot all read "0").
    api.post("/api/hits", json={"link": WRIST, "intensity": "hard"})

    def numeric_labels():
        texts = page.evaluate("Array.from(window.__jgPlotText || [])")
        nums = {t for t in texts if re.fullmatch(r"[−-]?\d+(\.\d+)?", t.strip())}
        return nums if len(nums) >= 4 else None

    labels = wait_for(numeric_labels, timeout=40, every=0.5, what="plot tick labels")
    assert len(labels) >= 4, labels
    titles = page.locator(".uplot .u-title").all_inner_texts()
    assert any(re.search(r"\((µrad|mrad|rad)\)", t) for t in titles), titles
    assert any("N·m/s" in t for t in titles), titles
    texts = page.evaluate("Array.from(window.__jgPlotText || [])")
    assert "session time (s)" in texts

    # Per chart, the y ticks uPlot computed now (viser's test hook exposes each chart):
    # never all the same label.
    def y_ticks():
        per_chart = page.evaluate(Y_TICKS)
        return (
            per_chart if len(per_chart) == 5 and all(len(set(v)) >= 2 for v in per_chart) else None
        )

    wait_for(y_ticks, timeout=30, every=0.5, what="distinct y tick labels on every chart")

    # Jump to the hit's event from the log: the plots freeze on it.
    ev = wait_for(lambda: [e for e in api.get("/api/events").json() if not e["planned"]])[-1]
    field = page.get_by_label("event #", exact=True)
    field.fill(str(ev["event_id"]))
    field.press("Tab")
    go = page.get_by_role("button", name="Plot this event")

    def frozen() -> bool:
        titles = page.locator(".uplot .u-title").all_inner_texts()
        if all(f"event #{ev['event_id']}" in t for t in titles):
            return True
        # Under load the number may reach the server after the first click: click again.
        go.click()
        return False

    wait_for(frozen, timeout=60, every=2.0, what="the plots frozen on the event")
    assert page.get_by_label("freeze").is_checked()
    assert page.get_by_label("pin this joint").is_checked()  # held on the event's joint
    page.get_by_role("button", name="Back to live").click()
    # The jump's pin goes with it: the plots follow new flags again.
    wait_for(
        lambda: (
            not page.get_by_label("pin this joint").is_checked()
            and not page.get_by_label("freeze").is_checked()
        ),
        timeout=20,
        what="live again, unpinned",
    )


def test_event_log_row_names_the_joints_and_the_peak_force(page, api):
    before = {h["hit_id"] for h in api.get("/api/hits").json()}
    api.post("/api/hits", json={"link": WRIST, "intensity": "hard"})

    def done_hit():
        new = [h for h in api.get("/api/hits").json() if h["hit_id"] not in before]
        return new[0] if new and new[0]["status"] == "done" else None

    hit = wait_for(done_hit, timeout=20, what="the hit done")

    def event():
        evs = [e for e in api.get("/api/events").json() if e.get("hit_id") == hit["hit_id"]]
        return evs[0] if evs and not evs[0]["open"] else None

    ev = wait_for(event, timeout=30, what="a closed event matched to the hit")
    names = {j["id"]: j["name"] for j in api.get("/api/robot").json()["joints"]}
    _tab(page, "Control")
    page.get_by_role("button", name="Open the event log (wide)").click()
    rows = page.locator(f"#jg-events tbody[data-event='{ev['event_id']}'] >> visible=true")
    row = rows.first
    row.wait_for(state="visible", timeout=30_000)
    text = row.inner_text()
    first = ev["joints"][0]
    assert f"{names[first['id']]} (ID {first['id']})" in text, text
    assert f"peak force {hit['peak_force']:.0f} N" in text, text
    assert f"hit #{hit['hit_id']}" in text and "unplanned" in text
    assert re.search(r"\+\d+ ms", text) and re.search(r"\d+ ms|open", text)
    # A number not in the log is said where it was asked for.
    field = page.get_by_label("event # to plot", exact=True)
    field.fill("9999")
    field.press("Tab")
    go = page.get_by_role("button", name="Plot this event")
    # (The Plots tab, hidden here, says it too.)
    missing = page.locator("text=event #9999 is not in the log >> visible=true").first

    def said() -> bool:
        if missing.is_visible():
            return True
        go.click()  # under load the number may reach the server after the first click
        return False

    wait_for(said, timeout=30, every=1.0, what="the log saying event #9999 is not in it")
    page.get_by_role("button", name="Close the event log").click()


def test_the_event_log_keeps_the_readers_place_when_an_event_arrives(page, api):
    """A new event rebuilds the Events tab's table; a reader scrolled down to older
    entries stays there (the table's scroller is viser's element, which the rebuild
    keeps), rather than being thrown back to the newest."""
    links = [WRIST, "l_arm_wr_p_link", "head_p_link", "r_leg_kn_p_link"]

    def closed() -> int:
        return sum(1 for e in api.get("/api/events").json() if not e["open"])

    def hit(i: int) -> None:
        n = closed()
        api.post("/api/hits", json={"link": links[i % len(links)], "intensity": "hard"})
        wait_for(lambda: closed() > n, timeout=30, what=f"hit {i}'s event closed")

    for i in range(14):  # rows enough to scroll in 55vh of a 640 px viewport
        hit(i)
    _tab(page, "Events")
    scroller = page.locator("div:has(> #jg-events) >> visible=true").first
    scroller.wait_for(state="visible", timeout=30_000)
    wait_for(
        lambda: scroller.evaluate("el => el.scrollHeight > el.clientHeight + 50"),
        timeout=30,
        what="the Events table taller than its scroller",
    )
    scroller.evaluate("el => { el.scrollTop = el.scrollHeight; }")
    bottom = scroller.evaluate("el => el.scrollTop")
    assert bottom > 50
    newest = max(e["event_id"] for e in api.get("/api/events").json())
    hit(99)
    row = page.locator(f"#jg-events tbody[data-event='{newest + 1}'] >> visible=true")
    wait_for(lambda: row.count() > 0, timeout=30, what="the new event's row in the tab")
    kept = scroller.evaluate("el => el.scrollTop")
    assert kept > bottom / 2, (bottom, kept)  # not back at the top (0)


def test_a_hit_no_joint_feels_is_listed_as_not_flagged(page, api):
    # A frontal chest hit loads no joint of the mounted robot (docs/detector.md).
    r = api.post("/api/hits", json={"link": "chest_link", "intensity": "hard",
                                    "direction": [-1.0, 0.0, 0.0]})  # fmt: skip
    assert r.status_code == 200, r.text
    hit_id = r.json()["hit_id"]

    def outcome():
        h = next((h for h in api.get("/api/hits").json() if h["hit_id"] == hit_id), None)
        return h if h is not None and h.get("flagged") is not None else None

    assert wait_for(outcome, timeout=30, what="the chest hit's outcome")["flagged"] is False
    _tab(page, "Events")
    row = page.locator(f"#jg-events tbody[data-hit='{hit_id}'] >> visible=true").first
    row.wait_for(state="visible", timeout=30_000)
    text = row.inner_text()
    assert "not flagged" in text and f"hit #{hit_id} on chest_link" in text, text
    assert "no joint flagged it" in text


def test_planned_contact_is_drawn_in_its_own_colour(page, api):
    _tab(page, "Control")
    page.get_by_text("Planned contact", exact=True).click()
    field = text_input(page, "joints (e.g. 13, r_arm_wr_p)")
    assert field.input_value() == ""  # no pre-filled joints to declare by accident
    field.fill("r_arm_sh_p2")
    dur = text_input(page, "duration (s)")
    dur.fill("600")
    dur.press("Tab")
    page.get_by_role("button", name="Declare expected contact").click()
    wait_for(
        lambda: (
            "planned contact declared" in page.get_by_text("marked links · ").first.inner_text()
        ),
        timeout=30,
        what="the view marking the planned link",
    )
    dismiss_notifications(page)  # toasts stack over the top-left, where the right arm is
    scene = Scene(api, VIEWPORT["width"], VIEWPORT["height"])
    xy = scene.pixel(scene.link_centre("r_arm_sh_p2_link"))

    def teal():
        img = shot(page)
        x, y = int(xy[0]), int(xy[1])
        p = img[y - 5 : y + 6, x - 5 : x + 6].astype(int)
        r, g, b = p[..., 0], p[..., 1], p[..., 2]
        return ((b - r > 50) & (g - r > 40) & (r < 200)).mean() > 0.4

    wait_for(teal, timeout=30, every=0.3, what="teal (planned) pixels on the upper arm")


def test_the_papers_preset_is_one_click_away_and_back(page, api):
    _tab(page, "Settings")
    try:
        page.get_by_role("button", name="paper", exact=True).click()
        paper = wait_for(
            lambda: (
                (c := api.get("/api/config").json())["mode"] == "conditions"
                and c["floor"] == [0.0, 0.0, 0.0]
                and c
            ),
            timeout=30,
            what="the paper's preset in force",
        )
        assert paper["update"] == "block" and paper["scale"] == [1.0, 1.0, 1.0]
        # The inputs follow: the detection mode shows the preset's.
        mode = page.get_by_label("detection mode")
        wait_for(lambda: mode.input_value() == "conditions", timeout=20, what="shown")
        page.get_by_role("button", name="default", exact=True).click()
        wait_for(
            lambda: api.get("/api/config").json()["mode"] == "either",
            timeout=30,
            what="the shipped default back",
        )
    finally:
        api.put("/api/config", json={"preset": "startup"})


@pytest.mark.parametrize(
    ("typed", "problem"),
    [("1e9", "got 1000000000"), ("2.5", "whole number"), ("abc", "not a number")],
)
def test_a_typed_setting_is_applied_as_typed_or_refused_naming_it(page, api, typed, problem):
    """viser's number input turned "1e9" into 19 and applied it: the panel's text
    inputs send what was typed, and a refusal quotes it."""
    _tab(page, "Settings")
    before = api.get("/api/config").json()
    field = text_input(page, "threshold window m (samples)")
    field.fill(typed)
    field.press("Tab")
    alert = page.get_by_role("alert").filter(has_text=problem)
    alert.first.wait_for(state="visible", timeout=30_000)
    assert "window" in alert.first.inner_text()
    wait_for(lambda: field.input_value() == str(before["window"]), timeout=20, what="reverted")
    assert api.get("/api/config").json()["window"] == before["window"]


def test_refused_settings_revert_in_the_page(page, api):
    _tab(page, "Settings")
    before = api.get("/api/config").json()
    field = text_input(page, "Hampel window Ws (samples)")
    field.fill("8")  # must be odd
    field.press("Tab")
    alert = page.get_by_role("alert").filter(has_text="hampel_window")
    alert.first.wait_for(state="visible", timeout=30_000)
    wait_for(lambda: field.input_value() == str(before["hampel_window"]), timeout=20)
    assert api.get("/api/config").json()["hampel_window"] == before["hampel_window"]
    if "mode" not in before:
        return
    # A dropdown refused (a residual mode needs calibrated thresholds) reverts too. The
    # simulator's default is calibrated: the paper's preset has no thresholds.
    mode = page.get_by_label("detection mode")
    assert api.put("/api/config", json={"preset": "paper"}).status_code == 200
    try:
        before = api.get("/api/config").json()
        assert before["residual_threshold"] is None
        wait_for(lambda: mode.input_value() == before["mode"], timeout=20, what="paper shown")
        mode.click()
        page.get_by_role("option", name="residual", exact=True).click()
        page.get_by_role("alert").filter(has_text="residual").first.wait_for(state="visible")
        wait_for(lambda: mode.input_value() == before["mode"], timeout=20, what="mode reverted")
        assert api.get("/api/config").json()["mode"] == before["mode"]
    finally:
        api.put("/api/config", json={"preset": "startup"})


def test_docs_load_with_no_outside_request(server, browser_ctx):
    outside: list[str] = []

    def route(r):
        host = urlparse(r.request.url).hostname or ""
        if host in ("127.0.0.1", "localhost", "::1"):
            r.continue_()
        else:
            outside.append(r.request.url)
            r.abort()

    pg = browser_ctx.new_page()
    try:
        pg.route("**/*", route)
        pg.goto(server.url + "/docs")
        pg.locator(".swagger-ui .info .title").wait_for(state="visible", timeout=60_000)
        assert "jointguard" in pg.locator(".swagger-ui .info .title").inner_text()
        pg.locator(".opblock").first.wait_for(state="visible", timeout=30_000)
        pg.goto(server.url + "/redoc")
        pg.locator("h1", has_text="jointguard").first.wait_for(state="visible", timeout=60_000)
        assert pg.locator("[data-section-id]").count() > 3  # the endpoints rendered
    finally:
        pg.close()
    # ReDoc's footer logo (a CDN URL) is stopped by the pages' own CSP before the network.
    assert outside == [], outside


def test_the_motion_choice_follows_a_motion_started_elsewhere(page, api):
    _tab(page, "Control")
    choice = page.get_by_label("motion", exact=True)
    try:
        assert api.post("/api/motion", json={"name": "wave"}).status_code == 200
        wait_for(lambda: choice.input_value() == "wave", timeout=20, what="wave shown")
        page.get_by_text("now: wave").wait_for(state="visible", timeout=20_000)
        # Joint targets take over: the choice keeps "wave", the line says what runs.
        target = {"targets": {"head_y": 0.1}}
        assert api.post("/api/motion", json=target).status_code == 200
        page.get_by_text("now: teleop").wait_for(state="visible", timeout=20_000)
        assert choice.input_value() == "wave"
    finally:
        assert api.post("/api/motion", json={"name": "idle"}).status_code == 200
    wait_for(lambda: choice.input_value() == "idle", timeout=20, what="idle shown again")
    page.get_by_text("now: idle").wait_for(state="visible", timeout=20_000)
