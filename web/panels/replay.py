"""The replay timeline: play, pause, step, speed, a seek slider, hit markers with jump-to,
and the recorded flags beside the new ones.

Shared by every client (one timeline per server); each action is gated per
client like every operator action (`Guard`), and goes to the backend's
`replay_control` (the session queues it as a "replay" command).
"""

from __future__ import annotations

import html
import logging
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import viser

from ..auth import Access
from ..protocol import JointMeta, MonitorBackend, ViewFrame
from .common import Guard, from_user

log = logging.getLogger("web")

SPEEDS = ("0.25", "0.5", "1", "2", "4", "10", "max")
LEAD = 0.5  # s before a hit marker that "Jump to hit" lands, so the impact is seen coming
MARKERS_LISTED = 8  # markers listed in the panel's text (all are in the jump picker)


def _speed_label(speed: Any) -> str:
    if speed == "max":
        return "max"
    return f"{float(speed):g}"


def status_text(st: Mapping[str, Any]) -> str:
    """One line: file, position / end, playing or paused, speed."""
    state = "ended" if st["ended"] else "playing" if st["playing"] else "paused"
    name = html.escape(str(st["file"]).rsplit("/", 1)[-1])
    return (
        f"**{name}** · {st['position']:.3f} / {st['end']:.3f} s · {state} · "
        f"{_speed_label(st['speed'])}×{' · loop' if st['loop'] else ''}"
    )


def marker_label(m: Mapping[str, Any]) -> str:
    """A hit marker as the list and the jump picker name it."""
    return f"hit {m['hit_id']} · {m['link']} @ {m['t']:.3f} s"


def markers_text(markers: Sequence[Mapping[str, Any]]) -> str:
    """The first `MARKERS_LISTED` markers (a trial's hundreds would push every other
    control off the panel); the picker below has them all."""
    if not markers:
        return "hit markers: none in this file"
    items = [
        html.escape(marker_label(m)) + ("" if m["contact"] else " (missed)")
        for m in markers[:MARKERS_LISTED]
    ]
    more = len(markers) - MARKERS_LISTED
    tail = f"\n\n… and {more} more: pick any in the list below" if more > 0 else ""
    return f"hit markers ({len(markers)}):\n\n" + "\n".join(f"- {x}" for x in items) + tail


def flags_text(joints: Sequence[JointMeta], f: ViewFrame | None) -> str:
    """Joints flagged now by the detector and by the recording's own, side by side."""
    if f is None or f.recorded_collision is None:
        return "recorded flags: none in this file"
    new = np.asarray(f.collision, dtype=bool)
    rec = np.asarray(f.recorded_collision, dtype=bool)

    def ids(mask: np.ndarray) -> str:
        return (
            ", ".join(f"{joints[i].id} {joints[i].name}" for i in np.flatnonzero(mask).tolist())
            or "—"
        )

    differ = "" if (new == rec).all() else " · **differ**"
    return f"flags now: {ids(new)}  \nrecorded: {ids(rec)}{differ}"


class ReplayPanel:
    """The timeline folder. `maybe` builds it only when the backend is replaying."""

    def __init__(
        self,
        gui: viser.GuiApi,
        backend: MonitorBackend,
        access: Access,
        joints: Sequence[JointMeta],
        status: Mapping[str, Any],
        order: float | None = None,
    ) -> None:
        self._b = backend
        self._access = access
        self._joints = list(joints)
        self._markers = list(status["hits"])
        self._last: dict[str, Any] = {}
        self.folder = gui.add_folder("Replay", order=order)
        with self.folder:
            self._status = gui.add_markdown(status_text(status))
            self._play = gui.add_button("Play", hint="play from here (from the start if ended)")
            self._pause = gui.add_button("Pause")
            self._step = gui.add_button("Step", hint="one cycle forward (pauses)")
            self._speed: viser.GuiDropdownHandle[str] = gui.add_dropdown(
                "speed", SPEEDS, initial_value=_nearest(status["speed"])
            )
            step = max(float(status["duration"]) / 1000.0, 1e-3)
            self._slider: viser.GuiSliderHandle[float] = gui.add_slider(
                "position (s)",
                min=float(status["start"]),
                max=float(status["end"]),
                step=step,
                initial_value=float(status["position"]),
            )
            self._flags = gui.add_markdown(flags_text(self._joints, None))
            self._markers_md = gui.add_markdown(markers_text(self._markers))
            labels = tuple(marker_label(m) for m in self._markers)
            self._jump_to = gui.add_dropdown(
                "hit", labels or ("none",), initial_value=(labels or ("none",))[0]
            )
            self._jump = gui.add_button("Jump to hit", disabled=not labels)
        self._play.on_click(lambda ev: self._act(ev, "Play", "play"))
        self._pause.on_click(lambda ev: self._act(ev, "Pause", "pause"))
        self._step.on_click(lambda ev: self._act(ev, "Step", "step"))
        self._speed.on_update(self._on_speed)
        self._slider.on_update(self._on_seek)
        self._jump.on_click(self._on_jump)

    @classmethod
    def maybe(
        cls,
        gui: viser.GuiApi,
        backend: MonitorBackend,
        access: Access,
        joints: Sequence[JointMeta],
        order: float | None = None,
    ) -> ReplayPanel | None:
        """The panel while replaying a recording (None otherwise), at `order` in the
        control panel (the viewer puts it right under the status)."""
        status_of: Callable[[], Mapping[str, Any]] | None = getattr(backend, "replay_status", None)
        if status_of is None:
            return None
        try:
            status = status_of()
        except ValueError:  # not a replay
            return None
        return cls(gui, backend, access, joints, status, order)

    # -- actions (viser's callback threads) ------------------------------------------------------

    def _act(self, event: Any, what: str, action: str, **kwargs: Any) -> None:
        client = getattr(event, "client", None)
        if client is None:
            return
        Guard(client, self._access)(
            f"Replay: {what}",
            lambda: self._b.replay_control(action, **kwargs),
            quiet=True,
        )

    def _on_speed(self, event: Any) -> None:
        if from_user(event):
            value = self._speed.value
            self._act(
                event, f"speed {value}", "set", speed=value if value == "max" else float(value)
            )

    def _on_seek(self, event: Any) -> None:
        if from_user(event):
            t = float(self._slider.value)
            self._last["slider"] = t  # the server's own echo must not fight the user's drag
            self._act(event, f"seek to {t:.3f} s", "seek", t=t)

    def _on_jump(self, event: Any) -> None:
        labels = [marker_label(m) for m in self._markers]
        if self._jump_to.value not in labels:
            return
        m = self._markers[labels.index(self._jump_to.value)]
        t = max(float(self._slider.min), float(m["t"]) - LEAD)
        self._act(event, f"jump to hit {m['hit_id']}", "seek", t=t)

    # -- refresh (the viewer's worker) -----------------------------------------------------------

    def update(self, f: ViewFrame | None) -> None:
        st = self._b.replay_status()
        self._set("status", self._status, status_text(st))
        self._set("flags", self._flags, flags_text(self._joints, f))
        pos = float(st["position"])
        if self._last.get("slider") != pos:
            self._last["slider"] = pos
            # viser 1.1.1 defines `value`'s setter apart from its getter: mypy sees no setter.
            self._slider.value = min(max(pos, self._slider.min), self._slider.max)  # type: ignore[misc]
        speed = _nearest(st["speed"])
        if self._last.get("speed") != speed:
            self._last["speed"] = speed
            self._speed.value = speed  # type: ignore[misc]  # viser: setter unseen, as above

    def _set(self, key: str, handle: Any, text: str) -> None:
        if self._last.get(key) != text:
            self._last[key] = text
            handle.content = text


def _nearest(speed: Any) -> str:
    """The dropdown entry for a speed (the closest one; an API client may set any)."""
    if speed == "max":
        return "max"
    finite = [s for s in SPEEDS if s != "max"]
    return min(finite, key=lambda s: abs(float(s) - float(speed)))
