"""`HitSpec`: one virtual hit as asked for, the single typed form shared by the API, the
session, the 3D view and the simulator.

The HTTP body and the view's click are turned into a `HitSpec` at the edge; it validates
itself (a `ValueError` naming the field), and `Simulator.launch(spec)` flies it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Literal, get_args

__all__ = [
    "DEFAULT_INTENSITY",
    "INTENSITIES",
    "MAX_HIT_IMPULSE",
    "MAX_HIT_SPEED",
    "HitMode",
    "HitSpec",
    "Intensity",
]

Intensity = Literal["light", "medium", "hard"]
HitMode = Literal["mallet", "pulse"]
INTENSITIES: tuple[str, ...] = get_args(Intensity)
HIT_MODES: tuple[str, ...] = get_args(HitMode)
#: The intensity of a hit that names none (the API, the view's default, `Simulator.hit`).
DEFAULT_INTENSITY: Intensity = "medium"
#: Bounds of an explicit mallet speed (m/s) and impulse (N·s): far above a hard hit (4 m/s,
#: 2.4 N·s), far below what would blow the physics up.
MAX_HIT_SPEED = 50.0
MAX_HIT_IMPULSE = 50.0
#: Smallest mallet speed (m/s) and impulse (N·s) a hit may ask for.
MIN_HIT_SPEED = MIN_HIT_IMPULSE = 1e-3
#: |coordinate| of a hit point, m: the robot stands within a few metres of the origin.
MAX_COORDINATE = 100.0

Vector3 = tuple[float, float, float]


def _finite(name: str, value: Any, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{name}: must be a number, got {type(value).__name__}")
    v = float(value)
    if not math.isfinite(v) or not lo <= v <= hi:
        raise ValueError(f"{name}: must be a finite number in [{lo:g}, {hi:g}], got {v:.6g}")
    return v


def _vector(name: str, value: Any) -> Vector3 | None:
    if value is None:
        return None
    if isinstance(value, str | bytes) or not hasattr(value, "__len__") or len(value) != 3:
        raise ValueError(f"{name}: must be 3 numbers (x, y, z; world frame)")
    x, y, z = (
        _finite(f"{name}[{i}]", v, -MAX_COORDINATE, MAX_COORDINATE) for i, v in enumerate(value)
    )
    return x, y, z


@dataclass(frozen=True)
class HitSpec:
    """A virtual hit on `link` (a MuJoCo body name).

    Attributes:
        link: the link to hit, e.g. "r_arm_wr_p_link".
        intensity: preset strength (mallet speed 1/2/4 m/s; pulse impulse 0.6/1.2/2.4 N·s);
            ignored when `speed` or `impulse` is given.
        speed: mallet speed at launch, m/s (mallet mode only).
        impulse: impulse, N·s (the pulse's, or the mallet's momentum).
        point: (3,) point on the link, world frame, m; default: its outer surface.
        direction: (3,) direction of travel, world frame (any length > 0).
        at: session time of the launch, s; None = now.
        mode: "mallet" (a physical head) or "pulse" (a half-sine force).
    """

    link: str
    intensity: Intensity = DEFAULT_INTENSITY
    speed: float | None = None
    impulse: float | None = None
    point: Vector3 | None = None
    direction: Vector3 | None = None
    at: float | None = None
    mode: HitMode = "mallet"

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if not isinstance(self.link, str) or not self.link:
            raise ValueError("link: must be a link name")
        if self.intensity not in INTENSITIES:
            raise ValueError(f"intensity: must be one of {', '.join(INTENSITIES)}")
        if self.mode not in HIT_MODES:
            raise ValueError(f"mode: must be one of {', '.join(HIT_MODES)}")
        if self.speed is not None:
            set_(self, "speed", _finite("speed", self.speed, MIN_HIT_SPEED, MAX_HIT_SPEED))
        if self.impulse is not None:
            impulse = _finite("impulse", self.impulse, MIN_HIT_IMPULSE, MAX_HIT_IMPULSE)
            set_(self, "impulse", impulse)
        if self.speed is not None and self.impulse is not None:
            raise ValueError("speed: give either speed or impulse, not both")
        if self.speed is not None and self.mode == "pulse":
            raise ValueError("speed: applies to mode 'mallet'; a pulse takes an impulse")
        set_(self, "point", _vector("point", self.point))
        set_(self, "direction", _vector("direction", self.direction))
        if self.direction is not None and math.hypot(*self.direction) < 1e-9:
            raise ValueError("direction: must not be the zero vector")
        if self.at is not None:
            set_(self, "at", _finite("at", self.at, 0.0, math.inf))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able (vectors as lists)."""
        d = asdict(self)
        for k in ("point", "direction"):
            if d[k] is not None:
                d[k] = list(d[k])
        return d

    def sim_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of `Simulator.hit`."""
        d = asdict(self)
        if self.speed is not None or self.impulse is not None:
            d["intensity"] = None
        return d
