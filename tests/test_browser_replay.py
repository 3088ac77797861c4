"""The replay timeline in a real browser: `jointguard serve --replay FILE --paused` with the
3D view, driven by Playwright in Debian's Chromium. One short test: the panel lists the
file's hit markers; Step, Play, Pause and "Jump to hit" move the replay (checked through
`GET /api/replay`)."""

from __future__ import annotations

import httpx
import playwright.sync_api as playwright_api
import pytest
from chromium_check import require_chromium
from polling import wait_for

from app.session import Session
from app.settings import AppSettings
from app.testing import ServerProcess, launch_chromium
from web.panels.replay import LEAD

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def _record(d) -> str:
    with Session(AppSettings(fast=True, policy="monitor", record_dir=d)) as live:
        live.start_recording(sender="test")
        t0 = live.t
        wait_for(lambda: live.t > t0 + 1.0, timeout=30)
        live.hit("r_arm_wr_p_link", intensity="hard", sender="test")
        wait_for(lambda: live.t > t0 + 3.0, timeout=60)
        live.stop_recording(sender="test")
    (path,) = d.glob("*.mcap")
    return str(path)


def test_the_timeline_steps_plays_pauses_and_jumps_to_a_hit(tmp_path):
    require_chromium()
    path = _record(tmp_path)
    with (
        ServerProcess("--replay", path, "--paused", "--viser-port", "0") as srv,
        httpx.Client(base_url=srv.url, timeout=10.0) as api,
        playwright_api.sync_playwright() as p,
    ):
        status = lambda: api.get("/api/replay").json()  # noqa: E731
        (marker,) = status()["hits"]
        ctx = launch_chromium(p, {"width": 900, "height": 640})
        try:
            page = ctx.new_page()
            page.set_default_timeout(90_000)
            page.goto(srv.view_url)
            page.get_by_text("hit markers (").first.wait_for(state="visible", timeout=60_000)
            assert page.get_by_text(f"hit {marker['hit_id']} · r_arm_wr_p_link").first.is_visible()
            # The timeline sits under the status, above the tabs (not below the sim's
            # controls, which refuse a replay).
            play = page.get_by_role("button", name="Play", exact=True).bounding_box()
            tab = page.get_by_role("tab", name="Control").bounding_box()
            assert play and tab and play["y"] < tab["y"], (play, tab)

            before = status()["cycle"]
            page.get_by_role("button", name="Step", exact=True).click()
            wait_for(lambda: status()["cycle"] == before + 1, timeout=30, what="one step")

            page.get_by_role("button", name="Play", exact=True).click()
            wait_for(lambda: status()["playing"], timeout=30, what="playing")
            page.get_by_role("button", name="Pause", exact=True).click()
            wait_for(lambda: not status()["playing"], timeout=30, what="paused")
            moved = status()["cycle"]
            assert moved > before + 1

            page.get_by_role("button", name="Jump to hit").click()
            target = max(status()["start"], marker["t"] - LEAD)
            wait_for(
                lambda: abs(status()["position"] - target) < 0.009,
                timeout=30,
                what=f"the position at {target:.3f} s",
            )
            # The panel follows: the status line shows the new position.
            wait_for(
                lambda: page.get_by_text(f"{status()['position']:.3f} /").first.is_visible(),
                timeout=30,
                what="the status line at the new position",
            )
        finally:
            ctx.close()
