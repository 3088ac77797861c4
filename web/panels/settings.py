"""Detector and reaction settings, per client, applied live through `backend.set_config`.

The inputs follow `detector.DetectorConfig`'s fields and types (`dataclasses.fields`,
`typing.get_type_hints`): a `Literal` field is a dropdown of its options, a number a
text input parsed here (`parse_number`), a 3-tuple one input per condition. `LABELS`
gives known fields a human label, unit and hint; a field it does not know still
appears, labelled from its name.
The floor of the two position conditions is entered in encoder counts (rad beside it).
"""

from __future__ import annotations

import dataclasses
import math
import threading
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, get_args, get_origin

import viser

from ..protocol import MonitorBackend
from .common import Guard, from_user, parse_number, show_number

CONDITIONS = ("C1 position change", "C2 tracking error", "C3 torque slope")
READ_ONLY = ("dt",)
DEBOUNCE_S = 0.5  # text inputs report every keystroke: apply once typing pauses


@dataclass(frozen=True)
class Label:
    """How a setting reads in the panel: label, unit (per condition for 3-vectors), hint."""

    label: str
    unit: str | tuple[str, str, str] = ""
    hint: str = ""


LABELS: dict[str, Label] = {
    "window": Label("threshold window m", "samples", "Δt = m·dt of history per threshold"),
    "hampel_window": Label("Hampel window Ws", "samples", "odd; the outlier filter's span"),
    "n_sigmas": Label("Hampel outlier limit", "× scaled MAD", "larger: fewer outliers"),
    "fill": Label("outlier replacement", "", "linear: interpolate · clip: clamp"),
    "update": Label("threshold update", "", "block: every m cycles · sliding: every cycle"),
    "fusion": Label("condition fusion", "", "how C1-C3 give the collision flag"),
    "scale": Label("threshold scale", ("×", "×", "×"), "threshold = scale · window value"),
    "floor": Label("threshold floor", ("counts", "counts", "N·m/s"), "lower bound"),
    "condition1": Label("C1 watches", "", "position (paper) · tracking: Δ(Pc − Pd)"),
    "grace": Label("grace after a commanded change", "s", "0 = off (paper)"),
    "grace_jerk": Label("commanded change", "rad/s²", "jump of commanded acceleration"),
    "grace_trigger": Label(
        "grace starts on",
        "",
        "jerk: a commanded acceleration jump · jerk+start: or a start from rest",
    ),
    "grace_scale": Label("thresholds in a grace", "×", "every joint, while any is in grace"),
    "mode": Label("detection mode", "", "conditions (paper) · residual · either · both"),
    "residual_gain": Label("residual observer gain K", "1/s", "bandwidth"),
    "residual_margin": Label("residual margin", "× threshold", "flag iff |r| > margin·thr"),
    "residual_median": Label("residual glitch median", "samples", "odd, 1 = off"),
    "residual_torque": Label(
        "residual torque source",
        "",
        "reading: the current sensor · servo: the fitted servo law; the thresholds belong "
        "to the source they were fitted on",
    ),
    "residual_adaptive": Label(
        "adaptive residual limit", "× recent |r|", "0 = off; never above margin·thr"
    ),
    "residual_adaptive_window": Label("adaptive limit history", "s", "recent = this long"),
    "residual_adaptive_floor": Label("adaptive limit floor", "N·m", "lowest limit"),
    "residual_adaptive_guard": Label(
        "adaptive limit guard", "s", "newest residual left out of 'recent'"
    ),
    "policy": Label("reaction policy", "", "monitor · hold the hit chain · stop everything"),
    "hold_time": Label("hold time", "s", "a chain holds this long after its last flag"),
}
#: Choices that make (nearly) every joint flag: warn beside them.
WARNINGS: dict[tuple[str, str], str] = {
    ("fusion", "any"): "⚠ any one condition flags: the whole robot flags at rest (noise).",
    ("mode", "residual"): "⚠ the paper's conditions are ignored in this mode.",
    ("residual_torque", "reading"): "⚠ the simulator's shipped thresholds are fitted on the "
    "servo law's residual: on the reading they flag at rest (configs/residual.toml has "
    "thresholds fitted on the reading).",
    ("n_sigmas", "0.0"): "⚠ 0: every torque sample off its local median is an outlier "
    "(the filter replaces nearly all of them).",
}
REACTION_TYPES: dict[str, Any] = {"hold_time": float}


def _literal_args(tp: Any) -> tuple[str, ...] | None:
    if get_origin(tp) is Literal:
        return tuple(str(a) for a in get_args(tp))
    return None


def _kind(tp: Any) -> str:
    """ "choice", "int", "float", "vector3", "bool" or "other" for a field's type."""
    if _literal_args(tp):
        return "choice"
    if tp is bool:
        return "bool"
    if tp is int:
        return "int"
    if tp is float:
        return "float"
    if get_origin(tp) is tuple and len(get_args(tp)) == 3 and Ellipsis not in get_args(tp):
        return "vector3"
    return "other"


def detector_fields() -> list[tuple[str, Any]]:
    """(name, type) of every `DetectorConfig` field, in declaration order."""
    from detector import DetectorConfig

    hints = typing.get_type_hints(DetectorConfig)
    return [(f.name, hints.get(f.name, f.type)) for f in dataclasses.fields(DetectorConfig)]


def count_lsb() -> float:
    """rad per count of the coarsest encoder (the floor's unit in this panel)."""
    from sim.robot import SERVO_CLASSES

    return max(s.position_lsb for s in SERVO_CLASSES.values())


class _Setting:
    """The widgets of one setting; `show(value)` displays an API value, `read()` returns one."""

    def __init__(self, key: str, widgets: list, show: Callable, read: Callable) -> None:
        self.key, self.widgets, self.show, self.read = key, widgets, show, read


#: What the presets a click restores are (the detector's settings replaced whole, the
#: reaction's kept).
PRESET_HINT = (
    "paper: the paper's preset exactly · default: this source's shipped setting (the "
    "simulator's: the quality campaign's winner) · startup: as this session started"
)


class SettingsPanel:
    """Inputs for the live settings. A change is applied after a short pause; a refused
    one (ValueError) is shown and every input reverts to the session's settings."""

    def __init__(
        self,
        gui: viser.GuiApi,
        guard: Guard,
        backend: MonitorBackend,
        config: Mapping[str, Any],
        disabled: bool,
        policies: Sequence[str] = ("monitor", "hold", "stop"),
        presets: Sequence[str] = (),
    ) -> None:
        """`presets`: the backend's detector presets (`MonitorBackend.presets`), offered as
        one-click buttons; none: no buttons."""
        self._gui, self._guard, self._backend = gui, guard, backend
        self._config: dict[str, Any] = dict(config)
        self._pending: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._timer: threading.Timer | None = None
        self._lsb = count_lsb()
        self.settings: dict[str, _Setting] = {}
        self._warn: dict[str, Any] = {}
        self._notes: dict[str, Any] = {}
        fields = [(n, t) for n, t in detector_fields() if n not in READ_ONLY]
        reaction = [("policy", Literal[tuple(policies)]), *REACTION_TYPES.items()]
        with gui.add_folder("Detector"):
            dt = config.get("dt")
            if dt:
                gui.add_markdown(f"control period dt = **{1000 * float(dt):.1f} ms** (fixed)")
            # One click to the paper's preset (or back): PUT /api/config {"preset": NAME}.
            self._presets: list[Any] = []  # buttons (viser's button groups cannot be greyed)
            if presets:
                gui.add_markdown("**start from a preset** (the detector's settings, whole):")
            for name in presets:
                b = gui.add_button(name, hint=PRESET_HINT, disabled=disabled)
                b.on_click(self._preset_handler(name))
                self._presets.append(b)
            for name, tp in fields:
                self._add(name, tp)
        with gui.add_folder("Reaction"):
            for name, tp in reaction:
                self._add(name, tp)
        for s in self.settings.values():
            for h in s.widgets:
                h.disabled = disabled
        self.sync(self._config, force=True)

    # -- building ------------------------------------------------------------------------
    def _add(self, key: str, tp: Any) -> None:
        gui, kind = self._gui, _kind(tp)
        lab = LABELS.get(key, Label(key.replace("_", " ")))
        unit = lab.unit if isinstance(lab.unit, str) else ""
        text = f"{lab.label} ({unit})" if unit else lab.label
        hint = f"{lab.hint} [{key}]" if lab.hint else f"[{key}]"
        if kind == "choice":
            options = _literal_args(tp) or ()
            h = gui.add_dropdown(text, options, initial_value=options[0], hint=hint)
            h.on_update(lambda ev: self._changed(ev, key))
            self._warn[key] = gui.add_html("", visible=False)
            self.settings[key] = _Setting(
                key, [h], lambda v: setattr(h, "value", str(v)), lambda: h.value
            )
        elif kind in ("int", "float"):
            # A text input, parsed here: viser's number input drops what it cannot parse
            # ("1e9" arrives as 19) and rounds to its step, and a live monitor must never
            # apply a value other than the one typed.
            number: Literal["int", "float"] = "int" if kind == "int" else "float"
            field = gui.add_text(text, "", hint=hint)
            field.on_update(lambda ev: self._changed(ev, key))
            if any(k == key for k, _ in WARNINGS):
                self._warn[key] = gui.add_html("", visible=False)
            self.settings[key] = _Setting(
                key,
                [field],
                lambda v: setattr(field, "value", show_number(v)),
                lambda: parse_number(field.value, number),
            )
        elif kind == "bool":
            box = gui.add_checkbox(text, False, hint=hint)
            box.on_update(lambda ev: self._changed(ev, key))
            self.settings[key] = _Setting(
                key, [box], lambda v: setattr(box, "value", bool(v)), lambda: bool(box.value)
            )
        elif kind == "vector3":
            self._add_vector(key, lab, hint)
        else:  # per-joint vectors and the like: shown, set elsewhere (API, config file)
            self._notes[key] = gui.add_markdown(f"{lab.label}: —")

    def _add_vector(self, key: str, lab: Label, hint: str) -> None:
        units = lab.unit if isinstance(lab.unit, tuple) else (lab.unit,) * 3
        counts = key == "floor"  # C1/C2 floor entered in encoder counts
        hs = []
        for k, cond in enumerate(CONDITIONS):
            u = units[k]
            h = self._gui.add_text(
                f"{lab.label} · {cond} ({u})" if u else f"{lab.label} · {cond}", "", hint=hint
            )
            h.on_update(lambda ev: self._changed(ev, key))
            hs.append(h)
        note = self._gui.add_markdown("") if counts else None
        lsb = self._lsb

        def factor(k: int) -> float:
            return lsb if counts and units[k] == "counts" else 1.0

        def show(v: Sequence[float]) -> None:
            for k, h in enumerate(hs):
                h.value = show_number(round(float(v[k]) / factor(k), 4))  # type: ignore[misc]  # viser 1.1.1 typing: value setter
            if note is not None:
                rad = [float(v[k]) for k in range(2)]
                note.content = (
                    f"floor = {1e6 * rad[0]:.1f} µrad (C1), {1e6 * rad[1]:.1f} µrad (C2); "
                    f"1 count = {1e6 * lsb:.2f} µrad (coarsest encoder)"
                )

        def read() -> list[float]:
            return [float(parse_number(h.value, "float")) * factor(k) for k, h in enumerate(hs)]

        self.settings[key] = _Setting(key, hs, show, read)

    # -- applying ------------------------------------------------------------------------
    def _changed(self, event: viser.GuiEvent, key: str) -> None:
        if not from_user(event):
            return
        with self._lock:  # read when typing pauses: "1e" is on the way to "1e-3"
            self._pending[key] = None
            if self._timer is not None:
                self._timer.cancel()
            self._timer = threading.Timer(DEBOUNCE_S, self._apply)
            self._timer.daemon = True
            self._timer.start()

    def _apply(self) -> None:
        with self._lock:
            keys, self._pending = list(self._pending), {}
        changes: dict[str, Any] = {}
        for key in keys:
            s = self.settings[key]
            try:
                changes[key] = s.read()
            except ValueError as e:
                typed = ", ".join(repr(str(h.value)) for h in s.widgets)
                self._guard(
                    f"Settings ({key}={typed})", _refuse(f"{key}: {e}"), on_error=self._revert
                )
        if changes:
            what = "Settings (" + ", ".join(f"{k}={_short(v)}" for k, v in changes.items()) + ")"
            self._guard(what, lambda: self._backend.set_config(changes), on_error=self._revert)

    def _preset_handler(self, name: str) -> Callable[[viser.GuiEvent], None]:
        return lambda _: self._preset(name)

    def _preset(self, name: str) -> None:
        self._guard(
            f"Settings: preset {name}",
            lambda: self._backend.set_config({"preset": name}),
            on_error=self._revert,
        )

    def _revert(self) -> None:
        self.sync(self._config, force=True)

    def sync(self, config: Mapping[str, Any], force: bool = False) -> None:
        """Show the session's current settings (skips inputs being edited unless `force`)."""
        with self._lock:
            pending = set(self._pending)
        for key, value in config.items():
            if key in self._notes:
                label = LABELS.get(key, Label(key.replace("_", " "))).label
                self._notes[key].content = f"{label}: {_short(value)} *(config file or API)*"
            s = self.settings.get(key)
            if s is None or value is None or (key in pending and not force):
                continue
            self._config[key] = value
            try:
                s.show(value)
            except Exception:  # an option this panel cannot show: leave the input alone
                continue
            self._show_warning(key, value)

    def _show_warning(self, key: str, value: Any) -> None:
        w = self._warn.get(key)
        if w is None:
            return
        if isinstance(value, float):
            value += 0.0  # -0.0 reads as 0.0
        text = WARNINGS.get((key, str(value)), "")
        w.content = (
            f"<div style='color:#b35c00;font-size:0.85em;padding:0 0.75em'>{text}</div>"
            if text
            else ""
        )
        w.visible = bool(text)

    def set_disabled(self, disabled: bool) -> None:
        for b in self._presets:
            b.disabled = disabled
        for s in self.settings.values():
            for h in s.widgets:
                h.disabled = disabled

    def close(self) -> None:
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()


def _refuse(message: str) -> Callable[[], None]:
    def refuse() -> None:
        raise ValueError(message)

    return refuse


def _short(v: Any) -> str:
    if isinstance(v, list | tuple):
        if len(v) > 4:
            return f"[{len(v)} values]"
        return "[" + ", ".join(_short(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:.4g}" if math.isfinite(v) else str(v)
    return str(v)
