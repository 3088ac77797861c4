"""Detector settings: one frozen, validated dataclass (spec §2-3, §6)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

__all__ = [
    "Condition1",
    "DetectorConfig",
    "Fill",
    "Fusion",
    "GraceTrigger",
    "Mode",
    "Update",
    "signal_settings",
]

Fill = Literal["linear", "clip"]
Update = Literal["block", "sliding"]
Fusion = Literal["all", "any", "majority"]
#: What condition 1 watches: the measured position's change (the paper) or the change of
#: the tracking error Pc − Pd (a commanded motion moves Pd too; an impact does not).
Condition1 = Literal["position", "tracking"]
#: What is a commanded change besides a jump of the commanded acceleration: nothing more, or
#: also a start from rest (detector/command.py).
GraceTrigger = Literal["jerk", "jerk+start"]
#: What gives the final flag: the paper's conditions, the momentum residual, or both fused.
Mode = Literal["conditions", "residual", "either", "both"]
#: The torque the momentum observer integrates: the servo's current reading, or the fitted
#: servo law computed from the encoders (docs/detector.md "The servo law's torque").
ResidualTorque = Literal["reading", "servo"]

# Cost model (docs/detector.md, "Cost limits"; measured by `python -m bench.cost`).
# A block step's costliest cycle (the threshold recompute) sorts `window` local windows
# of `hampel_window` samples per joint: measured ~45 ns per sample on a loaded 2-core
# machine, ~1.2 ms for 30 joints at window × hampel_window = 900. A sliding step re-sorts
# about `hampel_window` local windows every cycle. The limits keep the costliest step of
# 30 joints near a quarter of the 8 ms control cycle (2 ms).
#: Upper bound on the window, in cycles (2 s at 125 Hz): far more history than a
#: collision needs.
MAX_WINDOW = 250
#: Upper bound on the Hampel filter's local window, samples.
MAX_HAMPEL_WINDOW = 31
#: Upper bound on the residual's glitch median, samples.
MAX_RESIDUAL_MEDIAN = 9
#: Upper bounds of the adaptive residual limit: its factor, its history (s; a step takes
#: the largest of window/dt values per joint) and its floor (N·m).
MAX_ADAPTIVE, MAX_ADAPTIVE_WINDOW, MAX_ADAPTIVE_FLOOR = 100.0, 2.0, 1e4
#: Upper bound on the adaptive limit's guard, s: longer than any impact's load.
MAX_ADAPTIVE_GUARD = 0.1
#: Upper bound on the grace after a commanded change, s: a servo settles from a step of its
#: command within tenths of a second; a grace of seconds would leave a moving joint unwatched.
MAX_GRACE = 2.0
#: Lower bound on its history, s: over a few samples P is the noise itself, and c·P flags
#: noise (at rest: about one event a second at 0.05 s, quiet from 0.25 s on).
MIN_ADAPTIVE_WINDOW = 0.25
#: The range of every integer setting: what validation and the API's schema both bound.
INT_RANGES: dict[str, tuple[int, int]] = {
    "window": (3, MAX_WINDOW),
    "hampel_window": (1, MAX_HAMPEL_WINDOW),
    "residual_median": (1, MAX_RESIDUAL_MEDIAN),
}
#: The range (inclusive) of the decimal settings bounded by constants alone: what
#: validation and the API's schema both bound.
FLOAT_RANGES: dict[str, tuple[float, float]] = {
    "grace": (0.0, MAX_GRACE),
    "residual_adaptive_window": (MIN_ADAPTIVE_WINDOW, MAX_ADAPTIVE_WINDOW),
    "residual_adaptive_guard": (0.0, MAX_ADAPTIVE_GUARD),
}
#: Upper bound on window × hampel_window (samples sorted per joint at a block recompute).
MAX_WINDOW_WORK = 1000
#: Upper bounds on `scale` and on `floor` per condition (C1 rad per cycle, C2 rad, C3
#: N·m/s) and on `n_sigmas`: far above any calibration (a servo moves a few mrad a cycle),
#: low enough that no setting switches a condition off unnoticed (a floor of 1e300 was
#: accepted through the API: no value can exceed it).
MAX_SCALE = 100.0
MAX_FLOOR = (10.0, 10.0, 1e6)
MAX_N_SIGMAS = 100.0


def _triple(
    name: str, value: Any, most: tuple[float, float, float] | None = None
) -> tuple[float, float, float]:
    if isinstance(value, str | bytes):
        raise ValueError(f"{name} must be a sequence of 3 numbers, got {_r(value)}")
    try:
        items = tuple(_float(name, v) for v in value)
    except TypeError:
        raise ValueError(f"{name} must be a sequence of 3 numbers, got {_r(value)}") from None
    if len(items) != 3:
        raise ValueError(f"{name} must have 3 entries (one per condition), got {len(items)}")
    if any(v < 0 for v in items):
        raise ValueError(f"{name} entries must be >= 0, got {items}")
    for i, (v, hi) in enumerate(zip(items, most or (math.inf,) * 3, strict=True)):
        if v > hi:
            raise ValueError(
                f"{name}[{i}] must be at most {hi:g}, got {v:g} (more switches condition "
                f"C{i + 1} off)"
            )
    return items


@dataclass(frozen=True)
class DetectorConfig:
    """Settings of the collision detector; `DetectorConfig()` is the paper's preset.

    Attributes:
        dt: control period, s (THORMANG3: 0.008 s = 125 Hz).
        window: `m`, samples in the evaluation window (Δt = m·dt).
        hampel_window: `Ws`, odd length of the Hampel filter's local window.
        n_sigmas: outlier threshold of the Hampel filter, in scaled MADs.
        fill: how an outlier is replaced: "linear" (interpolate neighbours) or "clip".
        update: "block" (thresholds recomputed every m cycles) or "sliding" (every cycle).
        fusion: how the three condition bits give the final flag: "all", "any", "majority".
        scale: per-condition factor on the window requirement (position change, tracking
            error, torque slope).
        floor: per-condition lower bound on the effective threshold (rad, rad, N·m/s).
        condition1: "position" (the paper: v1 = |ΔPc|, T1 = max |ΔPc|) or "tracking"
            (v1 = |Δ(Pc − Pd)|, T1 = max |Δ(Pc − Pd)| over the window).
        grace: s after a commanded change (below) during which a joint's conditions do not
            raise its flag; 0 = none (the paper). At most MAX_GRACE s.
        grace_jerk: rad/s²: a change of the commanded acceleration between two cycles
            above this is a commanded change (a new target, a hold, a resume).
        grace_trigger: what else is a commanded change: "jerk" (only the above) or
            "jerk+start": also a start from rest, the command moving after 3 cycles
            unchanged (a motion that fades in from rest has no jerk to speak of, but the
            servo's lag still grows from nothing).
        grace_scale: factor (>= 1) on every joint's effective thresholds during `grace` s
            after a commanded change on any joint: the reaction torques of a commanded
            acceleration travel through the body to joints whose own command is steady.
        mode: "conditions" (the paper), "residual" (momentum observer only), "either" (OR
            of the two flags), "both" (AND).
        residual_gain: K, 1/s: bandwidth of the momentum observer (time constant 1/K).
        residual_margin: factor on every joint's threshold (the sweepable knob): flag iff
            |r| > margin·threshold.
        residual_threshold: per-joint threshold on |r|, N·m, in detector column order; None
            = not calibrated (a residual mode then refuses to start; `jointguard calibrate`
            writes one).
        residual_median: odd number of torque samples in the glitch median (1 = none);
            delays the residual by (w - 1) / 2 cycles.
        residual_gate: servo-consistency glitch gate, per joint N·m (None = off): a torque
            reading farther than this from the servo law `kp·(q_des − q) − kv·q̇` is
            replaced by the law's value (at most 2 cycles in a row), without delay. Needs
            the two fitted servo terms below.
        residual_torque: the torque the observer integrates: "reading" (the current
            sensor's) or "servo": the gate's servo law, computed from the encoders, whose
            noise is a fraction of the current reading's quantum; a reading farther than
            `residual_gate` from the law that the gate lets through (the law wrong for a
            while) stands in for it. Needs `residual_gate`.
        residual_servo_kp: servo law per joint (fitted by `jointguard calibrate`), N·m/rad.
        residual_servo_kv: servo law per joint (fitted by `jointguard calibrate`),
            N·m·s/rad.
        residual_servo_limit: the servos' torque limits, N·m (the law is clipped to them);
            None = unlimited.
        residual_adaptive: factor c of the adaptive residual limit (0 = off): outside a
            grace, a joint's limit margin·threshold is lowered to
            max(residual_adaptive_floor, c·P), P its largest |r| over the last
            `residual_adaptive_window` s, never raised: a joint whose residual has been
            quiet flags a smaller rise than the worst calibrated motion allows.
        residual_adaptive_window: s of residual history behind P (0.25 to 2 s).
        residual_adaptive_floor: N·m: the adaptive limit never goes below this.
        residual_adaptive_guard: s (0 to 0.1) of the newest residual left out of P: an
            impact's own rise cannot lift the limit it is tested against (the guard cells
            of a CFAR detector); 0 = P ends with the cycle before. Taken in whole cycles:
            to the nearest (halves up), at least one when > 0.
    """

    dt: float = 0.008
    window: int = 20
    hampel_window: int = 9
    n_sigmas: float = 3.0
    fill: Fill = "linear"
    update: Update = "block"
    fusion: Fusion = "all"
    scale: tuple[float, float, float] = field(default=(1.0, 1.0, 1.0))
    floor: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0))
    # --- command-aware conditions (docs/detector.md "Telling motion from impact"); the
    # --- defaults are the paper's reading.
    condition1: Condition1 = "position"
    grace: float = 0.0
    grace_jerk: float = 3.0
    grace_trigger: GraceTrigger = "jerk"
    grace_scale: float = 1.0

    # --- model-based residual (docs/detector.md "The momentum residual"); the defaults
    # --- leave the paper's conditions alone ("conditions" ignores every field below).
    mode: Mode = "conditions"
    residual_gain: float = 50.0
    residual_margin: float = 1.0
    residual_threshold: tuple[float, ...] | None = None
    residual_median: int = 5
    residual_gate: tuple[float, ...] | None = None
    residual_torque: ResidualTorque = "reading"
    residual_servo_kp: tuple[float, ...] | None = None
    residual_servo_kv: tuple[float, ...] | None = None
    residual_servo_limit: tuple[float, ...] | None = None
    residual_adaptive: float = 0.0
    residual_adaptive_window: float = 0.5
    residual_adaptive_floor: float = 0.1
    residual_adaptive_guard: float = 0.0

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "dt", _positive_float("dt", self.dt))
        set_(self, "n_sigmas", _nonneg_float("n_sigmas", self.n_sigmas))
        if self.n_sigmas > MAX_N_SIGMAS:
            raise ValueError(f"n_sigmas must be at most {MAX_N_SIGMAS:g}, got {self.n_sigmas:g}")
        set_(self, "window", _int("window", self.window))
        set_(self, "hampel_window", _int("hampel_window", self.hampel_window))
        hw = self.hampel_window
        # The windows this hampel_window allows, named in each window refusal: the bounds
        # alone (3..MAX_WINDOW) are not all usable with it.
        usable = ""
        if 1 <= hw <= MAX_HAMPEL_WINDOW and hw % 2 == 1:
            lo, hi = max(3, hw), min(MAX_WINDOW, MAX_WINDOW_WORK // hw)
            usable = f"; with hampel_window {hw}, window can be {lo} to {hi}"
        if not 3 <= self.window <= MAX_WINDOW:
            raise ValueError(
                f"window must be between 3 and {MAX_WINDOW} samples{usable}, got {self.window}"
            )
        if hw < 1 or hw % 2 == 0:
            raise ValueError(f"hampel_window must be a positive odd number, got {hw}")
        if hw > self.window:
            raise ValueError(f"hampel_window ({hw}) must not exceed window ({self.window}){usable}")
        if hw > MAX_HAMPEL_WINDOW:
            raise ValueError(
                f"hampel_window must be at most {MAX_HAMPEL_WINDOW} samples (its cost grows "
                f"with its square every cycle), got {hw}"
            )
        if self.window * hw > MAX_WINDOW_WORK:
            raise ValueError(
                f"window × hampel_window must be at most {MAX_WINDOW_WORK} (the cost of a "
                f"threshold update){usable}, got {self.window} × {hw}"
            )
        for name, options in (("fill", Fill), ("update", Update), ("fusion", Fusion)):
            value = getattr(self, name)
            if value not in get_args(options):
                raise ValueError(f"{name} must be one of {get_args(options)}, got {_r(value)}")
        set_(self, "scale", _triple("scale", self.scale, (MAX_SCALE,) * 3))
        set_(self, "floor", _triple("floor", self.floor, MAX_FLOOR))
        self._check_command()
        self._check_residual()

    def _check_command(self) -> None:
        """Validation of the command-aware options."""
        set_ = object.__setattr__
        if self.condition1 not in get_args(Condition1):
            raise ValueError(
                f"condition1 must be one of {get_args(Condition1)}, got {self.condition1!r}"
            )
        set_(self, "grace", _in_range("grace", self))
        set_(self, "grace_jerk", _positive_float("grace_jerk", self.grace_jerk))
        if self.grace_trigger not in get_args(GraceTrigger):
            raise ValueError(
                f"grace_trigger must be one of {get_args(GraceTrigger)}, got {self.grace_trigger!r}"
            )
        set_(self, "grace_scale", _float("grace_scale", self.grace_scale))
        if self.grace_scale < 1:
            raise ValueError(f"grace_scale must be >= 1, got {self.grace_scale}")

    def _check_residual(self) -> None:
        """Validation of the residual block (kept apart from the conditions' settings)."""
        set_ = object.__setattr__
        if self.mode not in get_args(Mode):
            raise ValueError(f"mode must be one of {get_args(Mode)}, got {self.mode!r}")
        set_(self, "residual_gain", _positive_float("residual_gain", self.residual_gain))
        if self.residual_gain * self.dt > 50:
            raise ValueError(
                f"residual_gain must be at most {50 / self.dt:g} 1/s at dt={self.dt}, "
                f"got {self.residual_gain}"
            )
        set_(self, "residual_margin", _positive_float("residual_margin", self.residual_margin))
        set_(self, "residual_median", _int("residual_median", self.residual_median))
        if not 1 <= self.residual_median <= MAX_RESIDUAL_MEDIAN or self.residual_median % 2 == 0:
            raise ValueError(
                f"residual_median must be an odd number from 1 to {MAX_RESIDUAL_MEDIAN}, "
                f"got {self.residual_median}"
            )
        self._check_adaptive()
        thr = self.residual_threshold
        if thr is not None:
            set_(self, "residual_threshold", _vector("residual_threshold", thr, positive=True))
        elif self.mode != "conditions":
            raise ValueError(
                f"residual_threshold is required with mode={self.mode!r}: per-joint N·m "
                "thresholds (run `jointguard calibrate`)"
            )
        for name in _RESIDUAL_VECTORS[1:]:
            value = getattr(self, name)
            if value is not None:
                positive = name in ("residual_gate", "residual_servo_limit")
                set_(self, name, _vector(name, value, positive=positive))
        kp, kv = self.residual_servo_kp, self.residual_servo_kv
        if self.residual_torque not in get_args(ResidualTorque):
            raise ValueError(
                f"residual_torque must be one of {get_args(ResidualTorque)}, "
                f"got {self.residual_torque!r}"
            )
        if self.residual_torque == "servo" and self.residual_gate is None:
            raise ValueError(
                "residual_torque='servo' needs residual_gate, residual_servo_kp and "
                "residual_servo_kv (the fitted servo law; `jointguard calibrate` writes them)"
            )
        if self.residual_gate is not None:
            if kp is None or kv is None:
                raise ValueError(
                    "residual_gate needs residual_servo_kp and residual_servo_kv (the servo "
                    "law it compares the torque with; `jointguard calibrate` fits them)"
                )
            lim = self.residual_servo_limit
            sizes = (len(self.residual_gate), len(kp), len(kv))
            if len(set(sizes)) > 1 or (lim is not None and len(lim) != sizes[0]):
                raise ValueError(
                    "residual_gate, residual_servo_kp, residual_servo_kv (and "
                    f"residual_servo_limit) must have as many entries each, got {sizes}"
                    + ("" if lim is None else f" and {len(lim)}")
                )

    def _check_adaptive(self) -> None:
        set_ = object.__setattr__
        c = _nonneg_float("residual_adaptive", self.residual_adaptive)
        if c != 0 and not 1 <= c <= MAX_ADAPTIVE:
            raise ValueError(
                f"residual_adaptive must be 0 (off) or from 1 to {MAX_ADAPTIVE:g}, got {c!r}"
            )
        set_(self, "residual_adaptive", c)
        set_(self, "residual_adaptive_window", _in_range("residual_adaptive_window", self))
        f = _positive_float("residual_adaptive_floor", self.residual_adaptive_floor)
        if f > MAX_ADAPTIVE_FLOOR:
            raise ValueError(
                f"residual_adaptive_floor must be at most {MAX_ADAPTIVE_FLOOR:g} N·m, got {f!r}"
            )
        set_(self, "residual_adaptive_floor", f)
        set_(self, "residual_adaptive_guard", _in_range("residual_adaptive_guard", self))

    @property
    def adaptive_cycles(self) -> int:
        """Cycles of residual history behind the adaptive limit (0 when it is off)."""
        if self.residual_adaptive == 0:
            return 0
        return max(1, round(self.residual_adaptive_window / self.dt))

    @property
    def adaptive_guard_cycles(self) -> int:
        """Newest cycles of residual left out of the adaptive limit's peak: the guard in
        whole cycles, to the nearest (halves up), at least 1 when the guard is on; 0: off."""
        g = self.residual_adaptive_guard
        return 0 if g == 0 else max(1, math.floor(g / self.dt + 0.5))

    @property
    def uses_residual(self) -> bool:
        """True when the final flag needs the momentum residual (momentum and beta inputs)."""
        return self.mode != "conditions"

    def replace(self, **changes: Any) -> DetectorConfig:
        """A validated copy with `changes` applied; unknown names raise ValueError."""
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise ValueError(f"unknown detector setting(s): {', '.join(sorted(unknown))}")
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DetectorConfig:
        """Build from a mapping such as the golden vectors' `config` JSON."""
        return cls().replace(**dict(data))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able: tuples become lists."""
        out = dataclasses.asdict(self)
        out["scale"] = list(self.scale)
        out["floor"] = list(self.floor)
        for name in _RESIDUAL_VECTORS:
            if out[name] is not None:
                out[name] = list(out[name])
        return out


def _r(value: Any) -> str:
    """`repr(value)`, cut short: an error never echoes unbounded input."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def signal_settings(settings: Mapping[str, Any]) -> dict[str, Any]:
    """`DetectorConfig` fields `settings` without the momentum residual's (`mode` and the
    `residual_*` fields): what a detector fed joint signals only, with no dynamic model,
    can run (the conditions)."""
    return {k: v for k, v in settings.items() if k != "mode" and not k.startswith("residual_")}


#: The residual's per-joint settings (tuples inside, lists in `to_dict`).
_RESIDUAL_VECTORS = (
    "residual_threshold",
    "residual_gate",
    "residual_servo_kp",
    "residual_servo_kv",
    "residual_servo_limit",
)


def _vector(name: str, value: Any, positive: bool) -> tuple[float, ...]:
    """A per-joint tuple of finite numbers (1..1024 of them), > 0 if `positive`."""
    if isinstance(value, str | bytes) or not hasattr(value, "__iter__"):
        raise ValueError(f"{name} must be a list of numbers, got {value!r}")
    items = tuple((_positive_float if positive else _float)(name, v) for v in value)
    if not 1 <= len(items) <= 1024:
        raise ValueError(f"{name} must have 1 to 1024 entries, got {len(items)}")
    return items


def _int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not _float(name, value).is_integer():
        raise ValueError(f"{name} must be a whole number, got {_r(value)}")
    return int(value)


def _in_range(name: str, cfg: DetectorConfig) -> float:
    """Field `name` of `cfg` (seconds) as a float within its `FLOAT_RANGES` entry."""
    v = _float(name, getattr(cfg, name))
    lo, hi = FLOAT_RANGES[name]
    if not lo <= v <= hi:
        raise ValueError(f"{name} must be from {lo:g} to {hi:g} s, got {v!r}")
    return v


def _float(name: str, value: Any) -> float:
    if isinstance(value, bool | str | bytes):
        raise ValueError(f"{name} must be a number, got {_r(value)}")
    try:
        out = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name} must be a number, got {_r(value)}") from None
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {_r(value)}")
    return out


def _positive_float(name: str, value: Any) -> float:
    out = _float(name, value)
    if out <= 0:
        raise ValueError(f"{name} must be > 0, got {_r(value)}")
    return out


def _nonneg_float(name: str, value: Any) -> float:
    out = _float(name, value)
    if out < 0:
        raise ValueError(f"{name} must be >= 0, got {_r(value)}")
    return out
