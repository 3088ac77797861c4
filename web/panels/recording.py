"""The recording indicator (shared by every client) and the start/stop buttons (per client,
token-gated like every operator action).

The status comes with each frame (`ViewFrame.health["recording"]`, the
`GET /api/health` object); the buttons call `MonitorBackend.start_recording()` /
`stop_recording()`, which the session applies as "recording" commands.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import viser

from ..protocol import MonitorBackend
from .common import Guard

__all__ = ["RecordingControls", "RecordingIndicator", "recording_text"]


def _size(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000.0
    return f"{n:.1f} GB"


def _clock(s: float) -> str:
    m, sec = divmod(max(float(s), 0.0), 60.0)
    return f"{int(m)}:{sec:04.1f}"


def recording_text(status: Mapping[str, Any] | None) -> str:
    """Markdown: `● REC file — m:ss.s, size` while recording, else the last file or "off"."""
    if not status:
        return "**Recording:** not available"
    file = status.get("file")
    detail = f"{_clock(status.get('duration', 0.0))}, {_size(status.get('bytes', 0))}"
    dropped = int(status.get("dropped", 0) or 0)
    if dropped:
        detail += f", **{dropped} dropped**"
    if status.get("error"):
        detail += f" — error: {status['error']}"
    if status.get("active"):
        return f"● **REC** `{file}` — {detail}"
    if file:
        state = "finished" if status.get("complete") else "unfinished"
        return f"**Recording:** off (last: `{file}`, {detail}, {state})"
    return "**Recording:** off"


class RecordingIndicator:
    """One markdown line in the shared status folder; re-sent only when it changes."""

    def __init__(self, gui: viser.GuiApi) -> None:
        self._md = gui.add_markdown(recording_text({"active": False}))
        self._text = ""

    def update(self, status: Mapping[str, Any] | None) -> None:
        text = recording_text(status)
        if text != self._text:
            self._text = text
            self._md.content = text


class RecordingControls:
    """A client's Start / Stop buttons (refused without the operator token)."""

    def __init__(self, gui: viser.GuiApi, guard: Guard, backend: MonitorBackend) -> None:
        self.start = gui.add_button("Start recording", hint="record the session to MCAP")
        self.stop = gui.add_button("Stop recording", hint="finish the MCAP file")

        # viser's callbacks return None (or a coroutine); the guard's bool is not for viser.
        def start(_: Any) -> None:
            guard("Start recording", backend.start_recording)

        def stop(_: Any) -> None:
            guard("Stop recording", backend.stop_recording)

        self.start.on_click(start)
        self.stop.on_click(stop)
        self._active, self._locked = False, False
        self.show(False)

    def show(self, active: bool) -> None:
        """Offer what can be done now: Start while idle, Stop while recording (neither in
        a read-only view, like every other control)."""
        self._active = active
        self.start.disabled = active or self._locked
        self.stop.disabled = not active or self._locked

    def set_locked(self, locked: bool) -> None:
        self._locked = locked
        self.show(self._active)
