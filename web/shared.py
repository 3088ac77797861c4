"""Panels every client sees alike (read-only displays), built once per server."""

from __future__ import annotations

from collections.abc import Sequence

import viser

from .config import ViewerConfig
from .panels.tables import banner, event_log, health_text, joint_table, marks_text
from .plots import JointPlots, SignalBuffer
from .protocol import JointMeta, ViewFrame


class SharedPanels:
    """Status banner, loop health, joint table, plots and event log.

    Also owns the containers the per-client controls are nested in
    (`status`, `access_folder`, `control_tab`, `settings_tab`). Content is
    re-sent only when it changed.
    """

    def __init__(self, gui: viser.GuiApi, joints: Sequence[JointMeta], cfg: ViewerConfig) -> None:
        self._joints = list(joints)
        self.status = gui.add_folder("Status")
        with self.status:
            self._banner = gui.add_markdown(banner(None))
            self._marks = gui.add_markdown(marks_text((), ()))
            self._health = gui.add_markdown(health_text({}))
        self.access_folder = gui.add_folder("Operator access", visible=cfg.token is not None)
        tabs = gui.add_tab_group()
        self.control_tab = tabs.add_tab("Control")
        self.settings_tab = tabs.add_tab("Detector")
        joints_tab = tabs.add_tab("Joints")
        plots_tab = tabs.add_tab("Plots")
        events_tab = tabs.add_tab("Events")
        with joints_tab:
            self._table = gui.add_html("")
        with events_tab:
            self._events = gui.add_html(event_log((), ()))
        with plots_tab:
            labels = tuple(f"{j.id} {j.name}" for j in self._joints)
            self._select = gui.add_dropdown("joint", labels, initial_value=labels[0])
            self._plots = JointPlots(gui)
        self.buffer = SignalBuffer(cfg.plot_points, len(self._joints))
        self._last: dict[str, str] = {}

    def _set(self, key: str, handle, text: str) -> None:
        if self._last.get(key) != text:
            self._last[key] = text
            handle.content = text

    def update(self, f: ViewFrame) -> None:
        """Refresh the text panels from the newest frame."""
        self._set("banner", self._banner, banner(f))
        self._set("health", self._health, health_text(f.health))
        self._set("table", self._table, joint_table(self._joints, f))
        self._set("events", self._events, event_log(f.events, f.hits))

    def show_marks(self, links: Sequence[str], codes) -> None:
        """List the links drawn in a state other than normal (codes into colors.STATES)."""
        self._set("marks", self._marks, marks_text(links, codes))

    def selected_joint(self) -> int:
        labels = [f"{j.id} {j.name}" for j in self._joints]
        return labels.index(self._select.value)

    def update_plots(self) -> None:
        self._plots.update(self.buffer, self.selected_joint())
