"""The view's recording panel in a real browser (Playwright + Debian's Chromium) against a
real `jointguard serve --fast --record DIR`: the indicator names the file being written, and
the Stop / Start buttons stop and start recordings (checked through the API and on disk)."""

from __future__ import annotations

import re

import httpx
import playwright.sync_api as playwright_api
import pytest
from chromium_check import require_chromium
from polling import wait_for

from app.testing import ServerProcess, launch_chromium
from recordings import read_recording

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    require_chromium()
    d = tmp_path_factory.mktemp("sessions")
    with ServerProcess("--fast", "--viser-port", "0", "--record", str(d)) as srv:
        with playwright_api.sync_playwright() as p:
            ctx = launch_chromium(p, {"width": 900, "height": 640})
            page = ctx.new_page()
            page.set_default_timeout(90_000)
            page.goto(srv.view_url)
            page.wait_for_selector("canvas", timeout=60_000)
            with httpx.Client(base_url=srv.url, timeout=30.0) as api:
                yield page, api, d
            ctx.close()


def test_the_indicator_and_the_buttons(setup):
    page, api, d = setup
    first = api.get("/api/recording").json()["file"]
    page.get_by_text(first).first.wait_for(state="visible", timeout=90_000)
    assert page.get_by_text("REC").first.is_visible()
    start = page.get_by_role("button", name="Start recording")
    stop = page.get_by_role("button", name="Stop recording")
    # Only what can be done now is offered: Stop while recording, Start once idle.
    wait_for(lambda: start.is_disabled() and stop.is_enabled(), timeout=30, what="Start off")
    stop.click()
    st = wait_for(lambda: (s := api.get("/api/recording").json())["complete"] and s,
                  timeout=60, what="the recording stopped by the button")  # fmt: skip
    assert not st["active"] and st["file"] == first
    page.get_by_text("Recording: off").first.wait_for(state="visible", timeout=60_000)
    wait_for(lambda: start.is_enabled() and stop.is_disabled(), timeout=30, what="Stop off")
    start.click()
    st = wait_for(lambda: (s := api.get("/api/recording").json())["active"] and s,
                  timeout=60, what="a recording started by the button")  # fmt: skip
    assert st["file"] != first
    page.get_by_text(st["file"]).first.wait_for(state="visible", timeout=60_000)
    rec = read_recording(d / first)
    senders = [(o["args"].get("action"), o["sender"]) for o in rec.operator]
    assert [a for a, _ in senders] == ["start", "stop"] and senders[0][1] == "cli"
    assert re.fullmatch(r"view:\d+", senders[1][1]), senders  # which browser tab stopped it
