"""Panels every client sees alike (read-only displays), built once per server."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import viser

from .config import ViewerConfig
from .panels.events import FILTERS, event_table
from .panels.recording import RecordingIndicator
from .panels.status import banner_html, health_html, legend_html
from .panels.tables import banner, fixed_lines, joint_table, marks_text
from .plots import JointPlots, SignalBuffer
from .protocol import JointMeta, ViewFrame

HISTORIES = ("10", "30", "60")  # s of plot history to choose from
EVENT_SPAN = (-1.0, 3.0)  # s around an event's start shown by "plot event"


class SharedPanels:
    """Stop/hold banner and colour legend (over the view), status, loop health, joint
    table, plots and event log.

    Also owns the containers the per-client controls are nested in
    (`status`, `access_folder`, `control_tab`, `settings_tab`). Content is
    re-sent only when it changed.
    """

    def __init__(self, gui: viser.GuiApi, joints: Sequence[JointMeta], cfg: ViewerConfig) -> None:
        self._joints = list(joints)
        self._cfg = cfg
        # position:fixed HTML: drawn across / over the 3D view, not inside the panel.
        self._banner_over = gui.add_html("")
        self._legend = gui.add_html(legend_html())
        self.status = gui.add_folder("Status")
        with self.status:
            # Fixed heights: what changes length here must not move the controls below.
            self._banner = gui.add_html(fixed_lines(banner(None), 2))
            self._health = gui.add_html(health_html({}))
            self._marks = gui.add_html(fixed_lines(marks_text((), ()), 3))
        self.recording_folder = gui.add_folder("Recording")  # + per-client buttons (viewer)
        with self.recording_folder:
            self.recording = RecordingIndicator(gui)
        self.access_folder = gui.add_folder("Operator access", visible=cfg.token is not None)
        tabs = gui.add_tab_group()
        self.control_tab = tabs.add_tab("Control")
        self.settings_tab = tabs.add_tab("Settings")
        joints_tab = tabs.add_tab("Joints")
        plots_tab = tabs.add_tab("Plots")
        events_tab = tabs.add_tab("Events")
        self.obstacles_tab = tabs.add_tab("Obstacles")  # filled by web.obstacles_view
        with joints_tab:
            self._table = gui.add_html("")
        with events_tab:
            self._filter = gui.add_dropdown("show", FILTERS, initial_value="all")
            self._events = gui.add_html(event_table((), (), self._joints))
        with plots_tab:
            labels = self._labels = tuple(f"{j.id} {j.name}" for j in self._joints)
            self._select = gui.add_dropdown("joint", labels, initial_value=labels[0])
            self._pin = gui.add_checkbox(
                "pin this joint", False, hint="unpinned: the plots follow the newest flag"
            )
            self._history = gui.add_dropdown("history (s)", HISTORIES, initial_value="30")
            self._freeze = gui.add_checkbox("freeze", False, hint="stop scrolling to read")
            self._event_no = gui.add_number("event #", 1, min=1, step=1)
            go = gui.add_button("Plot this event", hint="freezes the plots around it")
            live = gui.add_button("Back to live")
            self._plot_note = gui.add_markdown("")
            self._plots = JointPlots(gui, cfg.plot_points)
        go.on_click(lambda _: self._plot_event_no())
        self._pin.on_update(lambda _: self._pin_changed())
        live.on_click(lambda _: self._go_live())
        self.buffer = SignalBuffer(cfg.plot_history, len(self._joints))
        self._last: dict[str, str] = {}
        self._events_key: tuple = ()
        self._followed: object = None  # event id the plot joint last followed
        self._span: tuple[float, float] | None = None  # frozen window (s), None: live
        self._jump_pinned = False  # the pin was set by "Plot this event", not by a viewer
        self._span_tag = ""
        self._frame: ViewFrame | None = None

    def _set(self, key: str, handle, text: str) -> None:
        if self._last.get(key) != text:
            self._last[key] = text
            handle.content = text

    def update(self, f: ViewFrame) -> None:
        """Refresh the text panels from the newest frame."""
        self._frame = f
        self._set("over", self._banner_over, banner_html(f, self._joints))
        self._set("banner", self._banner, fixed_lines(banner(f), 2))
        self._set("health", self._health, health_html(f.health))
        self.recording.update(f.health.get("recording"))
        self._set("table", self._table, joint_table(self._joints, f))
        which = str(self._filter.value)
        # The session replaces these snapshots, never mutates them: rebuild on a new one.
        # (Holding the objects themselves, not their ids, which could be reused.)
        key = (f.events, f.hits, which, f.contacts)
        old = self._events_key
        if not old or any(old[i] is not key[i] for i in (0, 1, 3)) or old[2] != which:
            self._events_key = key
            table = event_table(f.events, f.hits, self._joints, which, contacts=f.contacts)
            self._set("events", self._events, table)
        self._follow(f)

    def _follow(self, f: ViewFrame) -> None:
        """Point the plots at the newest unplanned event's joint (unless pinned)."""
        if self._pin.value:
            return
        for ev in reversed(list(f.events)[-5:]):
            if ev.get("planned") or not ev.get("joints"):
                continue
            if ev.get("event_id") != self._followed:
                self._followed = ev.get("event_id")
                self._select_id(self._event_joint(ev, f.hits))
            return

    def _event_joint(self, ev: Mapping[str, Any], hits: Sequence[Mapping[str, Any]]) -> object:
        """The joint to plot for event `ev`: of the joints it flagged first (a hit's whole
        chain often flags in one cycle, listed by ID, shoulder before wrist), the one that
        moves the hit link when the event is a known hit; else the first of them."""
        joints = ev["joints"]
        t0 = min(float(j.get("t_first") or 0.0) for j in joints)
        first = [j.get("id") for j in joints if float(j.get("t_first") or 0.0) == t0]
        hit_id = ev.get("hit_id")
        hit = None if hit_id is None else next((h for h in hits if h.get("hit_id") == hit_id), None)
        if hit is not None:
            link_ids = {m.id for m in self._joints if m.link == hit.get("link")}
            for jid in first:
                if jid in link_ids:
                    return jid
        return first[0]

    def _select_id(self, joint_id: object) -> None:
        for label, j in zip(self._labels, self._joints):
            if j.id == joint_id:
                self._select.value = label  # type: ignore[misc]  # viser 1.1.1 typing: value setter
                return

    def jump_to_event(self, event_id: int) -> str | None:
        """Freeze the plots around event `event_id`, on its first joint; the message
        shown when it is not in the log (also in the Plots tab), else None."""
        f = self._frame
        ev = next((e for e in (f.events if f else ()) if e.get("event_id") == event_id), None)
        if ev is None:
            note = f"event #{event_id} is not in the log"
            self._plot_note.content = f"*{note}*"
            return note
        t0 = float(ev.get("t_start") or 0.0)
        # The tab's own field names the event plotted, however the jump was asked for (the
        # wide log's jump left it at another number beside "Frozen on event #N").
        if self._event_no.value != event_id:
            self._event_no.value = event_id  # type: ignore[misc]  # viser 1.1.1 typing: value setter
        if ev.get("joints"):
            # Held on this joint while frozen; "Back to live" lets go unless a viewer had
            # pinned it already.
            self._jump_pinned = self._jump_pinned or not self._pin.value
            self._pin.value = True  # type: ignore[misc]  # viser 1.1.1 typing: value setter
            self._select_id(self._event_joint(ev, f.hits if f else ()))
        self._span = (t0 + EVENT_SPAN[0], t0 + EVENT_SPAN[1])
        self._span_tag = f" · event #{event_id}"
        self._freeze.value = True  # type: ignore[misc]  # viser 1.1.1 typing: value setter
        self._plot_note.content = (
            f"**Frozen on event #{event_id}** (t = {t0:.2f} s); *Back to live* to scroll again."
        )
        self.update_plots(force=True)
        return None

    def _plot_event_no(self) -> None:
        self.jump_to_event(int(self._event_no.value))  # a miss is noted in the tab

    def _go_live(self) -> None:
        self._span, self._span_tag = None, ""
        self._freeze.value = False  # type: ignore[misc]  # viser 1.1.1 typing: value setter
        self._plot_note.content = ""
        if self._jump_pinned:  # follow the newest flag again, from the newest event on
            self._jump_pinned = False
            self._pin.value = False  # type: ignore[misc]  # viser 1.1.1 typing: value setter
            self._followed = None

    def _pin_changed(self) -> None:
        # A viewer's own click on "pin this joint" is theirs to undo, not "Back to live"'s.
        # (Our own writes of the pin land here too; `_jump_pinned` is set before them.)
        if not self._pin.value:
            self._jump_pinned = False

    def show_marks(self, links: Sequence[str], codes) -> None:
        """List the links drawn in a state other than normal (codes into colors.STATES)."""
        self._set("marks", self._marks, fixed_lines(marks_text(links, codes), 3))

    def selected_joint(self) -> int:
        return self._labels.index(self._select.value)

    def update_plots(self, force: bool = False) -> None:
        if self._freeze.value and not force:
            return
        if self._span is not None:
            t0, t1 = self._span
        else:
            last = self.buffer.t_last
            if last is None:
                return
            t0, t1 = last - float(self._history.value), last
        self._plots.update(self.buffer, self.selected_joint(), t0, t1, self._span_tag)
