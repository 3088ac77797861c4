"""Synchronous validation of operator commands, before they are queued.

Everything here runs on the caller's thread, so bad input is refused with an
`InvalidInput` naming the field and nothing reaches the loop.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

from app.errors import InvalidInput
from app.settings import POLICIES
from app.sources import JointSpec

__all__ = [
    "INTENSITIES",
    "check_config_changes",
    "check_hit",
    "check_planned",
    "check_targets",
]

INTENSITIES = ("light", "medium", "hard")
# Settings of the reaction, changed through the same PUT /api/config as the detector's.
REACTION_KEYS = ("policy", "hold_time")
READ_ONLY_DETECTOR_KEYS = ("dt",)


def _number(field: str, value: Any, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InvalidInput(field, f"must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise InvalidInput(field, f"must be > 0, got {value!r}")
    return float(value)


def _vector3(field: str, value: Any) -> tuple[float, float, float] | None:
    if value is None:
        return None
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 3:
        raise InvalidInput(field, f"must be 3 numbers (x, y, z in m, world frame), got {value!r}")
    x, y, z = (_number(f"{field}[{i}]", v) for i, v in enumerate(value))
    return x, y, z


def check_hit(
    links: Sequence[str],
    link: Any,
    intensity: Any,
    speed: Any,
    impulse: Any,
    point: Any,
    direction: Any,
    at: Any,
    mode: Any,
    now: float,
) -> dict[str, Any]:
    """The keyword arguments for `Controls.hit`, or `InvalidInput`."""
    if not isinstance(link, str) or link not in links:
        raise InvalidInput("link", f"unknown link {link!r}; known links: {', '.join(links)}")
    if intensity is not None and intensity not in INTENSITIES:
        raise InvalidInput("intensity", f"{intensity!r} is not one of {', '.join(INTENSITIES)}")
    if speed is not None:
        speed = _number("speed", speed, positive=True)
    if impulse is not None:
        impulse = _number("impulse", impulse, positive=True)
    if speed is not None and impulse is not None:
        raise InvalidInput("speed", "give either speed or impulse, not both")
    if speed is not None or impulse is not None:
        intensity = None  # an explicit speed or impulse overrides the preset
    elif intensity is None:
        intensity = "medium"
    p = _vector3("point", point)
    d = _vector3("direction", direction)
    if d is not None and math.hypot(*d) < 1e-9:
        raise InvalidInput("direction", "must not be the zero vector")
    if at is not None:
        at = _number("at", at)
        if at < now:
            raise InvalidInput("at", f"{at} s is in the past (session time is {now:.3f} s)")
    if mode is not None and mode not in ("mallet", "pulse"):
        raise InvalidInput("mode", f"{mode!r} is not one of mallet, pulse")
    return {
        "link": link,
        "intensity": intensity,
        "speed": speed,
        "impulse": impulse,
        "point": p,
        "direction": d,
        "at": at,
        "mode": mode,
    }


def check_targets(joints: Sequence[JointSpec], targets: Any) -> dict[str, float]:
    """Joint name → target (rad), each known and inside its limits."""
    if not isinstance(targets, Mapping) or not targets:
        raise InvalidInput("targets", "must be a non-empty object of joint name → rad")
    by_name = {j.name: j for j in joints}
    out = {}
    for name, value in targets.items():
        j = by_name.get(name)
        if j is None:
            raise InvalidInput(f"targets.{name}", f"unknown joint {name!r}")
        v = _number(f"targets.{name}", value)
        if not j.lower <= v <= j.upper:
            raise InvalidInput(
                f"targets.{name}", f"{v} rad is outside the joint's limits [{j.lower}, {j.upper}]"
            )
        out[name] = v
    return out


def check_planned(joints: Sequence[JointSpec], joint_ids: Any, duration: Any) -> list[int]:
    ids = {j.id for j in joints}
    if isinstance(joint_ids, str | bytes) or not isinstance(joint_ids, Sequence) or not joint_ids:
        raise InvalidInput("joints", "must be a non-empty list of joint IDs")
    for i, jid in enumerate(joint_ids):
        if isinstance(jid, bool) or not isinstance(jid, int) or jid not in ids:
            raise InvalidInput(f"joints[{i}]", f"unknown joint ID {jid!r}")
    _number("duration", duration, positive=True)
    return list(joint_ids)


def check_config_changes(cfg: Any, changes: Any) -> tuple[Any, dict[str, Any]]:
    """Validate a partial `PUT /api/config` body against detector config `cfg`.

    Returns the new `DetectorConfig` and the reaction changes. Each detector
    key is tried on its own first so that the error names the field at fault.
    """
    if not isinstance(changes, Mapping):
        raise InvalidInput("body", "must be an object of settings")
    det_keys = {f.name for f in dataclasses.fields(cfg)}
    det: dict[str, Any] = {}
    reaction: dict[str, Any] = {}
    for key, value in changes.items():
        if key in READ_ONLY_DETECTOR_KEYS:
            raise InvalidInput(key, "is the control cycle and cannot change while running")
        if key in det_keys:
            if isinstance(value, list):
                value = tuple(value)
            try:
                cfg.replace(**{key: value})
            except (ValueError, TypeError) as e:
                raise InvalidInput(key, str(e)) from None
            det[key] = value
        elif key == "policy":
            if value not in POLICIES:
                raise InvalidInput("policy", f"{value!r} is not one of {', '.join(POLICIES)}")
            reaction[key] = value
        elif key == "hold_time":
            reaction[key] = _number("hold_time", value, positive=True)
        else:
            known = sorted((det_keys - set(READ_ONLY_DETECTOR_KEYS)) | set(REACTION_KEYS))
            raise InvalidInput(key, f"unknown setting; known: {', '.join(known)}")
    try:
        new = cfg.replace(**det) if det else cfg
    except (ValueError, TypeError) as e:
        raise InvalidInput(next(iter(det)), str(e)) from None
    return new, reaction
