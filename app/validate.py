"""Synchronous validation of operator commands, before they are queued.

Everything here runs on the caller's thread, so bad input is refused with an
`InvalidInput` naming the field and nothing reaches the loop. The rules belong
to the packages that own the concepts (`DetectorConfig` validates detector
settings as a whole, `sim.HitSpec` a hit); this module only merges, maps their
errors to the field at fault, and checks what depends on the session (known
links and joints, the session clock). Messages never echo unbounded input.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any, Literal, get_args

from app.errors import InvalidInput
from app.settings import POLICIES
from app.sources import JointSpec
from sim import HIT_HORIZON, HitSpec

__all__ = [
    "HIT_FIELDS",
    "MAX_PLANNED_DURATION",
    "PRESETS",
    "REACTION_KEYS",
    "READ_ONLY_DETECTOR_KEYS",
    "check_config_changes",
    "check_hit",
    "check_planned",
    "check_targets",
    "field_of",
    "hit_spec",
    "short",
]

#: Named detector settings a `PUT /api/config` may start from ({"preset": NAME}, other keys
#: on top): the paper's preset exactly, this source's shipped default (for the simulator:
#: the setting that won the quality campaign), or what this session started with (the
#: default under the --config file).
Preset = Literal["paper", "default", "startup"]
PRESETS: tuple[str, ...] = get_args(Preset)

# Settings of the reaction, changed through the same PUT /api/config as the detector's.
REACTION_KEYS = ("policy", "hold_time")
READ_ONLY_DETECTOR_KEYS = ("dt",)
MAX_HOLD_TIME = 3600.0  # s
MAX_PLANNED_DURATION = 3600.0  # s of declared expected contact

_FIELD = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*(?:\[\d+\])?)[:\s]")


def short(value: Any, limit: int = 60) -> str:
    """`repr(value)` cut to `limit` characters: error messages never echo unbounded input."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def field_of(message: str, known: Sequence[str], default: str = "body") -> str:
    """The field a package's error message starts with ("window must be ...", "size[1]:
    ..." → "size": the index stays in the message), if it is one of `known`."""
    m = _FIELD.match(message)
    if m and m.group(1).split("[")[0] in known:
        return m.group(1).split("[")[0]
    return default


def _number(field: str, value: Any, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InvalidInput(field, f"must be a number, got {type(value).__name__}")
    v = float(value)
    if not math.isfinite(v) or not lo < v <= hi:
        raise InvalidInput(field, f"must be a finite number in ({lo:g}, {hi:g}], got {v:.6g}")
    return v


#: The fields of a hit (`sim.HitSpec`): what a hit's error may name.
HIT_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(HitSpec))


def hit_spec(link: Any, **kwargs: Any) -> HitSpec:
    """A `HitSpec` from loose arguments (None = the default), or `InvalidInput`."""
    given = {k: v for k, v in kwargs.items() if v is not None}
    try:
        return HitSpec(link=link, **given)
    except ValueError as e:
        field, text = field_of(str(e), HIT_FIELDS, "link"), str(e).split(": ", 1)[-1]
        raise InvalidInput(field, text) from None
    except TypeError as e:
        raise InvalidInput("body", str(e)) from None


def check_hit(spec: HitSpec, links: Sequence[str], now: float) -> None:
    """What a `HitSpec` cannot check itself: the link exists, `at` is not past or too far."""
    if spec.link not in links:
        # Every known link would not fit in an error (it is cut at 200 characters): point
        # to where they are listed, with a few first ones.
        first = ", ".join(links[:4])
        raise InvalidInput(
            "link",
            f"unknown link {short(spec.link)}; the robot's {len(links)} links are listed by "
            f"GET /api/robot (e.g. {first}, ...)",
        )
    if spec.at is not None:
        if spec.at < now:
            raise InvalidInput("at", f"{spec.at:.6g} s is in the past (session time {now:.3f} s)")
        if spec.at > now + HIT_HORIZON:
            raise InvalidInput(
                "at",
                f"{spec.at:.6g} s is more than {HIT_HORIZON:g} s ahead of session time "
                f"{now:.3f} s (hits are planned at most {HIT_HORIZON:g} s ahead)",
            )


def check_targets(joints: Sequence[JointSpec], targets: Any) -> dict[str, float]:
    """Joint name → target (rad), each known and inside its limits."""
    if not isinstance(targets, Mapping) or not targets:
        raise InvalidInput("targets", "must be a non-empty object of joint name → rad")
    if len(targets) > len(joints):
        raise InvalidInput("targets", f"names {len(targets)} joints; the robot has {len(joints)}")
    by_name = {j.name: j for j in joints}
    out = {}
    for name, value in targets.items():
        j = by_name.get(name)
        if j is None:
            # The name as sent (cut short), like a known joint's: no repr() quotes.
            shown = str(name) if len(str(name)) <= 40 else str(name)[:37] + "..."
            raise InvalidInput(f"targets.{shown}", "unknown joint (GET /api/robot lists them)")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InvalidInput(f"targets.{name}", f"must be a number, got {type(value).__name__}")
        v = float(value)
        if not math.isfinite(v) or not j.lower <= v <= j.upper:
            raise InvalidInput(
                f"targets.{name}",
                f"{v:.6g} rad is outside the joint's limits [{j.lower:g}, {j.upper:g}]",
            )
        out[name] = v
    return out


def check_planned(joints: Sequence[JointSpec], joint_ids: Any, duration: Any) -> list[int]:
    ids = {j.id for j in joints}
    if isinstance(joint_ids, str | bytes) or not isinstance(joint_ids, Sequence) or not joint_ids:
        raise InvalidInput("joints", "must be a non-empty list of joint IDs")
    if len(joint_ids) > len(ids):
        raise InvalidInput("joints", f"lists {len(joint_ids)} IDs; the robot has {len(ids)} joints")
    first: dict[int, int] = {}
    for i, jid in enumerate(joint_ids):
        if isinstance(jid, bool) or not isinstance(jid, int) or jid not in ids:
            raise InvalidInput(f"joints[{i}]", f"unknown joint ID {short(jid, 30)}")
        if jid in first:
            raise InvalidInput(
                f"joints[{i}]", f"joint ID {jid} is listed twice (joints[{first[jid]}])"
            )
        first[jid] = i
    _number("duration", duration, 0.0, MAX_PLANNED_DURATION)
    return list(joint_ids)


def check_config_changes(
    cfg: Any,
    current: Mapping[str, Any],
    changes: Any,
    presets: Mapping[str, Any] | None = None,
) -> tuple[Any, dict[str, Any]]:
    """Merge a partial `PUT /api/config` body into the settings in force and validate the
    result as a whole.

    `cfg` is the `DetectorConfig` in force and `current` the `GET /api/config` object.
    Read-only fields are accepted when unchanged, so a GET body can be sent back as it is.
    `presets` maps each `Preset` name to its `DetectorConfig`: `"preset"` in `changes`
    starts from it instead of `cfg`. Returns the new `DetectorConfig` (validated by the
    detector package itself) and the reaction changes.
    """
    if not isinstance(changes, Mapping):
        raise InvalidInput("body", "must be an object of settings")
    det_keys = [f.name for f in dataclasses.fields(cfg)]
    known = sorted((set(det_keys) - set(READ_ONLY_DETECTOR_KEYS)) | set(REACTION_KEYS))
    det: dict[str, Any] = {}
    reaction: dict[str, Any] = {}
    if "preset" in changes:
        name = changes["preset"]
        if name not in PRESETS or presets is None or name not in presets:
            raise InvalidInput("preset", f"{short(name)} is not one of {', '.join(PRESETS)}")
        cfg = presets[name]
    for key, value in changes.items():
        if key == "preset":
            continue
        if key in READ_ONLY_DETECTOR_KEYS:
            if value != current.get(key):
                raise InvalidInput(key, "is the control cycle and cannot change while running")
        elif key in det_keys:
            det[key] = tuple(value) if isinstance(value, list) else value
        elif key == "policy":
            if value not in POLICIES:
                raise InvalidInput("policy", f"{short(value)} is not one of {', '.join(POLICIES)}")
            reaction[key] = value
        elif key == "hold_time":
            reaction[key] = _number("hold_time", value, 0.0, MAX_HOLD_TIME)
        else:
            raise InvalidInput(short(key, 40), f"unknown setting; known: {', '.join(known)}")
    if not det:
        return cfg, reaction
    try:
        return cfg.replace(**det), reaction
    except (ValueError, TypeError) as e:
        raise InvalidInput(field_of(str(e), det_keys, next(iter(det))), str(e)) from None
