"""Detector settings, per client, applied live through `backend.set_config`."""

from __future__ import annotations

import threading
from collections.abc import Mapping
from typing import Any

import viser

from ..protocol import MonitorBackend
from .common import Guard, from_user

# Paper preset, used until the session reports its config.
DEFAULTS: dict[str, Any] = {
    "window": 20,
    "hampel_window": 9,
    "n_sigmas": 3.0,
    "fill": "linear",
    "update": "block",
    "fusion": "all",
    "scale": (1.0, 1.0, 1.0),
    "floor": (0.0, 0.0, 0.0),
}
CHOICES = {
    "fill": ("linear", "clip"),
    "update": ("block", "sliding"),
    "fusion": ("all", "any", "majority"),
}
HINTS = {
    "window": "m, samples in the threshold window (Δt = m·dt)",
    "hampel_window": "Ws, odd length of the Hampel filter's local window",
    "n_sigmas": "outlier threshold in scaled MADs",
    "fill": "outlier replacement",
    "update": "block: thresholds every m cycles; sliding: every cycle",
    "fusion": "how C1-C3 combine into the collision flag",
    "scale": "threshold = max(scale · T_window, floor) per condition",
    "floor": "lower bound of each threshold (rad, rad, N·m/s)",
}
DEBOUNCE_S = 0.5  # number inputs report every keystroke: apply once typing pauses


class SettingsPanel:
    """Inputs for the detector's live settings. A change is applied after a
    short pause; a refused one (ValueError) is shown and the input reverts."""

    def __init__(
        self,
        gui: viser.GuiApi,
        guard: Guard,
        backend: MonitorBackend,
        config: Mapping[str, Any],
        disabled: bool,
    ) -> None:
        self._guard, self._backend = guard, backend
        self._config = {**DEFAULTS, **{k: v for k, v in config.items() if k in DEFAULTS}}
        self._pending: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._timer: threading.Timer | None = None
        self.inputs: dict[str, Any] = {}
        for key, value in self._config.items():
            hint = HINTS[key]
            if key in CHOICES:
                h = gui.add_dropdown(key, CHOICES[key], initial_value=str(value), hint=hint)
            elif key in ("window", "hampel_window"):
                h = gui.add_number(key, int(value), min=1, step=1, hint=hint)
            elif key == "n_sigmas":
                h = gui.add_number(key, float(value), min=0.0, step=0.1, hint=hint)
            else:
                h = gui.add_vector3(key, tuple(float(x) for x in value), step=0.01, hint=hint)
            h.disabled = disabled
            h.on_update(lambda ev, _k=key: self._changed(ev, _k))
            self.inputs[key] = h

    def _changed(self, event: viser.GuiEvent, key: str) -> None:
        if not from_user(event):
            return
        value = event.target.value
        if key in ("window", "hampel_window") and float(value).is_integer():
            value = int(value)
        with self._lock:
            self._pending[key] = list(value) if isinstance(value, tuple) else value
            if self._timer is not None:
                self._timer.cancel()
            self._timer = threading.Timer(DEBOUNCE_S, self._apply)
            self._timer.daemon = True
            self._timer.start()

    def _apply(self) -> None:
        with self._lock:
            changes, self._pending = self._pending, {}
        if changes:
            what = "Detector settings (" + ", ".join(f"{k}={v}" for k, v in changes.items()) + ")"
            self._guard(what, lambda: self._backend.set_config(changes), on_error=self._revert)

    def _revert(self) -> None:
        self.sync(self._config, force=True)

    def sync(self, config: Mapping[str, Any], force: bool = False) -> None:
        """Show the session's current settings (skips inputs being edited)."""
        with self._lock:
            pending = set(self._pending)
        for key, h in self.inputs.items():
            if key not in config or (key in pending and not force):
                continue
            v = config[key]
            if key in CHOICES and v not in CHOICES[key]:
                continue  # an option this panel does not know: leave the input alone
            self._config[key] = v
            h.value = tuple(float(x) for x in v) if key in ("scale", "floor") else v

    def set_disabled(self, disabled: bool) -> None:
        for h in self.inputs.values():
            h.disabled = disabled

    def close(self) -> None:
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
