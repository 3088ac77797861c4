"""Detector settings: one frozen, validated dataclass (spec §2-3, §6)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

__all__ = ["DetectorConfig", "Fill", "Fusion", "Update"]

Fill = Literal["linear", "clip"]
Update = Literal["block", "sliding"]
Fusion = Literal["all", "any", "majority"]

#: Upper bound on the stored window, in cycles (about 1 min at 125 Hz): past
#: that the detector would be holding far more history than a collision needs.
MAX_WINDOW = 8192


def _triple(name: str, value: Any) -> tuple[float, float, float]:
    if isinstance(value, str | bytes):
        raise ValueError(f"{name} must be a sequence of 3 numbers, got {value!r}")
    try:
        items = tuple(_float(name, v) for v in value)
    except TypeError:
        raise ValueError(f"{name} must be a sequence of 3 numbers, got {value!r}") from None
    if len(items) != 3:
        raise ValueError(f"{name} must have 3 entries (one per condition), got {len(items)}")
    if any(v < 0 for v in items):
        raise ValueError(f"{name} entries must be >= 0, got {items}")
    return items  # type: ignore[return-value]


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

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "dt", _positive_float("dt", self.dt))
        set_(self, "n_sigmas", _nonneg_float("n_sigmas", self.n_sigmas))
        set_(self, "window", _int("window", self.window))
        set_(self, "hampel_window", _int("hampel_window", self.hampel_window))
        if not 3 <= self.window <= MAX_WINDOW:
            raise ValueError(
                f"window must be between 3 and {MAX_WINDOW} samples, got {self.window}"
            )
        if self.hampel_window < 1 or self.hampel_window % 2 == 0:
            raise ValueError(
                f"hampel_window must be a positive odd number, got {self.hampel_window}"
            )
        if self.hampel_window > self.window:
            raise ValueError(
                f"hampel_window ({self.hampel_window}) must not exceed window ({self.window})"
            )
        for name, options in (("fill", Fill), ("update", Update), ("fusion", Fusion)):
            value = getattr(self, name)
            if value not in get_args(options):
                raise ValueError(f"{name} must be one of {get_args(options)}, got {value!r}")
        set_(self, "scale", _triple("scale", self.scale))
        set_(self, "floor", _triple("floor", self.floor))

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
        return out


def _int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not _float(name, value).is_integer():
        raise ValueError(f"{name} must be a whole number, got {value!r}")
    return int(value)


def _float(name: str, value: Any) -> float:
    if isinstance(value, bool | str | bytes):
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return out


def _positive_float(name: str, value: Any) -> float:
    out = _float(name, value)
    if out <= 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return out


def _nonneg_float(name: str, value: Any) -> float:
    out = _float(name, value)
    if out < 0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return out
