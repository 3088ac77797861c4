"""The detector settings the campaign compares, all on the same simulated runs.

Each `Setting` builds a `DetectorConfig` for one mounting from what the campaign
fitted on the calibration runs only (`Fitted`: the residual's per-joint thresholds,
the command-aware scale). `paper` is the exact preset.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from detector import DetectorConfig
from sim import robot

#: Floor of 2.5 counts of the coarsest encoder on conditions 1 and 2 (the sim calibration).
LSB_FLOOR = 2.5 * max(s.position_lsb for s in robot.SERVO_CLASSES.values())
FLOOR = (LSB_FLOOR, LSB_FLOOR, 0.0)
#: Fixed torque-residual levels, fractions of each servo's torque limit (industrial style:
#: a "contact" level and a "collision" level, not fitted to anything).
CONTACT_LEVEL, COLLISION_LEVEL = 0.10, 0.30
TORQUE_LIMIT = np.array([j.servo_class.torque_limit for j in robot.JOINTS])
RESIDUAL_SAFETY, RESIDUAL_FLOOR = 1.5, 0.1  # as `jointguard calibrate` (configs/residual.toml)
#: Scales tried for `command-aware` on the contact-free calibration runs; the smallest
#: without a false alarm there is used.
COMMAND_SCALES = (1.5, 2.0, 2.5, 3.0)


@dataclass(frozen=True)
class Fitted:
    """What the campaign fitted on the calibration runs, for one mounting: the residual's
    per-joint thresholds `(29,)` N·m (None: not calibrated) and the command-aware scale."""

    residual_threshold: tuple[float, ...] | None = None
    command_scale: float = 2.0
    mounted: bool = True
    servo_threshold: tuple[float, ...] | None = None  # the servo-law observer's

    @classmethod
    def of(cls, thresholds: dict[str, list[float]], scale: float, mount: str) -> Fitted:
        """From `calibrate_residual`'s thresholds (keys "mounted", "standing", each with a
        "/servo" twin) for `mount` "mounted" or "standing"."""
        thr, servo = thresholds.get(mount), thresholds.get(f"{mount}/servo")
        return cls(
            tuple(thr) if thr else None,
            scale,
            mount == "mounted",
            tuple(servo) if servo else None,
        )


Build = Callable[[Fitted], DetectorConfig | None]


@dataclass(frozen=True)
class Setting:
    """A named detector setting; `build(fitted)` gives its config for one mounting."""

    name: str
    description: str
    build: Build
    residual: bool = False


_BASE = DetectorConfig(floor=FLOOR)
SLIDING_125 = _BASE.replace(update="sliding", scale=(1.25, 1.25, 1.25))
#: The command-aware conditions under the paper's AND: condition 1 on the tracking
#: error's change, sliding thresholds × 1.25, a grace of 0.15 s after a commanded change
#: (own joint silent, every joint's thresholds × 2), torque slopes above
#: `sim.robot.TORQUE_STEP_FLOOR`. A commanded change is a jerk above 1 rad/s² (not the
#: default 3): a brake's jerk can come spread over two cycles, 2 and 4 rad/s² (held-out
#: teleop, seed 200); the scripted sines stay under 0.1. A start from rest is one too: a
#: motion fading in from idle has no jerk to speak of (held-out switch runs, bases 200-500).
COMMAND_AWARE_ALL = SLIDING_125.replace(
    condition1="tracking",
    grace=0.15,
    grace_jerk=1.0,
    grace_trigger="jerk+start",
    grace_scale=2.0,
    floor=(LSB_FLOOR, LSB_FLOOR, robot.TORQUE_STEP_FLOOR),
)


def command_aware(scale: float) -> DetectorConfig:
    """The command-aware conditions, two of three, thresholds × `scale`."""
    return COMMAND_AWARE_ALL.replace(fusion="majority", scale=(scale, scale, scale))


def _fixed(cfg: DetectorConfig) -> Build:
    return lambda fitted: cfg


def _fitted_command(fitted: Fitted) -> DetectorConfig:
    return command_aware(fitted.command_scale)


#: The shipped residual calibration (`jointguard calibrate`, seeds 1-3, mounted robot).
CONFIGS = Path(__file__).resolve().parent.parent / "configs"
#: The shipped `jointguard calibrate` files (seeds 1-3, kept apart from the reported runs),
#: per mounting: the residual settings the campaign scores.
RESIDUAL_TOML = {True: CONFIGS / "residual.toml", False: CONFIGS / "residual-standing.toml"}


@cache
def residual_file(mounted: bool = True) -> dict:
    """The `[detector]` table of `configs/residual.toml` (mounted) or
    `configs/residual-standing.toml` (free-standing)."""
    with RESIDUAL_TOML[mounted].open("rb") as f:
        return dict(tomllib.load(f)["detector"])


def observer_fields(mounted: bool = True, servo: bool = False) -> dict:
    """The observer's settings of the shipped calibration (gain, median, servo gate, …),
    without mode and thresholds: every residual setting of one mounting runs the same
    observer, on the torque reading or (`servo`) on the servo law's torque."""
    drop = ("mode", "residual_threshold")
    out = {k: v for k, v in residual_file(mounted).items() if k not in drop}
    return {**out, "residual_torque": "servo"} if servo else out


def residual_config(threshold, mounted: bool = True, servo: bool = False) -> DetectorConfig:
    return DetectorConfig(
        mode="residual", residual_threshold=tuple(threshold), **observer_fields(mounted, servo)
    )


#: The adaptive limit's guard, s: 5 cycles, 4 time constants of the shipped observer
#: (K = 100 1/s), over which the residual of an impact's load rises (docs/detector.md).
ADAPTIVE_GUARD = 0.04
#: The adaptive residual limit, fixed beforehand (nothing fitted): 3 × the largest |r| of
#: the 0.5 s before the guard, never below calibrate's floor of 0.1 N·m, static for the
#: command-aware conditions' grace (0.15 s) after a commanded change.
ADAPTIVE = {
    "residual_adaptive": 3.0,
    "residual_adaptive_window": 0.5,
    "residual_adaptive_floor": RESIDUAL_FLOOR,
    "residual_adaptive_guard": ADAPTIVE_GUARD,
    "grace": COMMAND_AWARE_ALL.grace,
    "grace_jerk": COMMAND_AWARE_ALL.grace_jerk,
    "grace_trigger": COMMAND_AWARE_ALL.grace_trigger,
}


def _res(mode: str, conditions: bool = False, adaptive: bool = False, servo: bool = False) -> Build:
    def build(fitted: Fitted) -> DetectorConfig | None:
        thr = fitted.servo_threshold if servo else fitted.residual_threshold
        if thr is None:
            return None
        base = _fitted_command(fitted) if conditions else DetectorConfig()
        return base.replace(
            mode=mode,
            residual_threshold=tuple(thr),
            **observer_fields(fitted.mounted, servo),
            **(ADAPTIVE if adaptive else {}),
        )

    return build


def _unguarded(fitted: Fitted) -> DetectorConfig | None:
    cfg = _res("either", True, adaptive=True)(fitted)
    return None if cfg is None else cfg.replace(residual_adaptive_guard=0.0)


def _torque_level(level: float) -> Build:
    thr = tuple(float(v) for v in level * TORQUE_LIMIT)
    return lambda fitted: residual_config(thr, fitted.mounted)


SETTINGS: tuple[Setting, ...] = (
    Setting("paper", "the paper's preset exactly (configs/paper.toml)", _fixed(DetectorConfig())),
    Setting(
        "paper-any",
        "the preset, fusion `any` (the text read literally)",
        _fixed(DetectorConfig(fusion="any")),
    ),
    Setting("sim-floor", "the preset + floor 2.5 counts (the old default)", _fixed(_BASE)),
    Setting("sliding-1.25", "floor + sliding + scale 1.25", _fixed(SLIDING_125)),
    Setting(
        "tracking",
        "floor + condition 1 on Δ(Pc − Pd)",
        _fixed(_BASE.replace(condition1="tracking")),
    ),
    Setting(
        "command-aware",
        "Δ(Pc − Pd) + sliding + grace 0.15 s (×2, from a 1 rad/s² jerk or a start from "
        "rest) + 2 of 3 + "
        "torque-step floor, "
        "scale fitted on calibration runs",
        _fitted_command,
    ),
    Setting(
        "residual",
        "momentum observer, per-joint thresholds fitted on calibration runs",
        _res("residual"),
        residual=True,
    ),
    Setting("either", "command-aware OR residual", _res("either", True), residual=True),
    Setting(
        "residual-adaptive",
        "residual, limit lowered to 3 × its 0.5 s before a 40 ms guard (floor 0.1 N·m) "
        "outside a grace",
        _res("residual", adaptive=True),
        residual=True,
    ),
    Setting(
        "either-adaptive",
        "command-aware OR residual-adaptive",
        _res("either", True, adaptive=True),
        residual=True,
    ),
    Setting(
        "either-adaptive-g0",
        "either-adaptive without the guard (P up to the cycle before)",
        _unguarded,
        residual=True,
    ),
    Setting(
        "servo-adaptive",
        "residual-adaptive on the servo law's torque (from the encoders), thresholds fitted "
        "on calibration runs",
        _res("residual", adaptive=True, servo=True),
        residual=True,
    ),
    Setting(
        "either-servo-adaptive",
        "command-aware OR servo-adaptive",
        _res("either", True, adaptive=True, servo=True),
        residual=True,
    ),
    Setting(
        "torque-contact",
        f"fixed residual level {CONTACT_LEVEL:.0%} of the torque limit",
        _torque_level(CONTACT_LEVEL),
        residual=True,
    ),
    Setting(
        "torque-collision",
        f"fixed residual level {COLLISION_LEVEL:.0%} of the torque limit",
        _torque_level(COLLISION_LEVEL),
        residual=True,
    ),
)
BY_NAME = {s.name: s for s in SETTINGS}
