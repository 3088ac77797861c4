"""Request and response bodies of the HTTP API (pydantic), the JSON edge of the typed core.

Requests are strict (no string or bool coercion), forbid unknown fields and
non-finite numbers, and bound every size. The settings body is generated from
`detector.DetectorConfig` (its fields, `Literal` options and docstring), so a
detector option exists in the API the moment it exists in the detector. A hit
body becomes a `sim.HitSpec`, the one typed hit of the product.
"""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, create_model, model_validator

from app.settings import Policy
from app.validate import MAX_HOLD_TIME, MAX_PLANNED_DURATION, Preset, hit_spec
from detector import DetectorConfig
from detector.config import FLOAT_RANGES, INT_RANGES
from sim import HitMode, HitSpec, Intensity
from sim.hitspec import MAX_HIT_IMPULSE, MAX_HIT_SPEED, MIN_HIT_IMPULSE, MIN_HIT_SPEED

__all__ = [
    "ConfigResponse",
    "ConfigUpdate",
    "ErrorResponse",
    "EventResponse",
    "HealthResponse",
    "HitRecordResponse",
    "HitRequest",
    "HitResponse",
    "MotionRequest",
    "MotionResponse",
    "NoFields",
    "PlannedRequest",
    "PlannedResponse",
    "RobotResponse",
    "StateResponse",
    "StopClearResponse",
]

MAX_NAME = 64  # characters of a link, joint or motion name
MAX_INT = 2**31  # no integer setting is near this; bounds what a client can make us parse


class _Request(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


class NoFields(_Request):
    """The body of a request that takes none: absent or `{}`; any field is refused (422
    naming it) rather than ignored."""


class _Response(BaseModel):
    # Responses may carry more than documented (sources add fields): keep them.
    model_config = ConfigDict(extra="allow")


def _json_type(tp: Any, name: str = "") -> Any:
    """The JSON form of `DetectorConfig` field `name`'s type: tuples become bounded lists
    (JSON has arrays; OpenAPI tools read lists), integers and bounded decimals get their
    setting's range (`detector.config.INT_RANGES`, `FLOAT_RANGES`), the rest stays as it
    is."""
    origin = typing.get_origin(tp)
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return Annotated[list[args[0]], Field(max_length=256)]  # type: ignore[valid-type]
        return Annotated[list[args[0]], Field(min_length=len(args), max_length=len(args))]  # type: ignore[valid-type]
    if origin in (Union, types.UnionType):
        return Union[tuple(_json_type(a, name) for a in typing.get_args(tp))]  # noqa: UP007
    if tp is int:
        lo, hi = INT_RANGES.get(name, (-MAX_INT, MAX_INT))
        return Annotated[int, Field(ge=lo, le=hi)]
    if tp is float and name in FLOAT_RANGES:
        flo, fhi = FLOAT_RANGES[name]
        return Annotated[float, Field(ge=flo, le=fhi)]
    return tp


def _attribute_docs(cls: type) -> dict[str, str]:
    """`name: text` entries of a Google-style `Attributes:` docstring section."""
    doc = cls.__doc__ or ""
    out: dict[str, str] = {}
    section = doc.split("Attributes:", 1)[-1] if "Attributes:" in doc else ""
    name = None
    for line in section.splitlines():
        m = re.match(r"^\s{4,8}(\w+): (.*)$", line)
        if m:
            name = m.group(1)
            out[name] = m.group(2).strip()
        elif name and line.strip():
            out[name] += " " + line.strip()
        elif not line.strip() and out:
            name = None
    return out


def _no_default(schema: dict[str, Any]) -> None:
    """Leave a partial update's placeholder default out of its field's schema."""
    schema.pop("default", None)


_DET_FIELDS = dataclasses.fields(DetectorConfig)
_DET_TYPES = typing.get_type_hints(DetectorConfig)
_DET_DOCS = _attribute_docs(DetectorConfig)
_REACTION_DOCS = {
    "policy": "reaction to an unplanned collision: monitor (report), hold (the chain), stop, "
    "retract (hold after backing off along the commanded path)",
    "hold_time": "s a chain stays held after its last unplanned flag (policy hold)",
}

#: A partial `PUT /api/config` body: any detector setting (docs/spec/detector.md) and the
#: reaction. `dt` is read-only: accepted only unchanged, so a GET body can be sent back.
#: Generated at import; to a type checker it is a request model like the others.
#: A field left out is unchanged (its default None is never validated, nor sent: the
#: changes are the fields set); `null` is a value only where the setting admits None
#: (the per-joint residual settings), so the schema offers it only there.
_update_fields: dict[str, Any] = {
    f.name: (
        _json_type(_DET_TYPES[f.name], f.name),
        Field(None, description=_DET_DOCS.get(f.name), json_schema_extra=_no_default),
    )
    for f in _DET_FIELDS
}
_update_fields["preset"] = (
    Preset,
    Field(
        None,
        description="start from named settings, other fields on top: paper (the paper's "
        "preset exactly), default (this source's shipped default), startup (as started)",
        json_schema_extra=_no_default,
    ),
)
_update_fields["policy"] = (
    Policy,
    Field(None, description=_REACTION_DOCS["policy"], json_schema_extra=_no_default),
)
_update_fields["hold_time"] = (
    float,
    Field(
        None,
        gt=0,
        le=MAX_HOLD_TIME,
        description=_REACTION_DOCS["hold_time"],
        json_schema_extra=_no_default,
    ),
)
_ConfigUpdate: Any = create_model(
    "ConfigUpdate",
    __base__=_Request,
    __doc__="A partial settings change; validated as a whole after merging.",
    **_update_fields,
)


if typing.TYPE_CHECKING:

    class ConfigUpdate(_Request):
        """A partial settings change; validated as a whole after merging."""

else:
    ConfigUpdate = _ConfigUpdate


def config_changes(body: BaseModel) -> dict[str, Any]:
    """The fields a `ConfigUpdate` actually sets (tuples as given)."""
    return body.model_dump(exclude_unset=True)


#: The settings in force (`GET /api/config`): every detector setting and the reaction.
_response_fields: dict[str, Any] = {
    f.name: (_json_type(_DET_TYPES[f.name], f.name), Field(description=_DET_DOCS.get(f.name)))
    for f in _DET_FIELDS
}
_response_fields["policy"] = (Policy, Field(description=_REACTION_DOCS["policy"]))
_response_fields["hold_time"] = (float, Field(description=_REACTION_DOCS["hold_time"]))
_ConfigResponse: Any = create_model("ConfigResponse", __base__=_Response, **_response_fields)

if typing.TYPE_CHECKING:

    class ConfigResponse(_Response):
        """The settings in force."""

else:
    ConfigResponse = _ConfigResponse


Vector3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Name = Annotated[str, Field(min_length=1, max_length=MAX_NAME)]


class HitRequest(_Request):
    """A virtual mallet hit (the JSON form of `sim.HitSpec`). `speed` or `impulse` override
    `intensity`."""

    link: Name = Field(description="the link (MuJoCo body) to hit, e.g. r_arm_wr_p_link")
    intensity: Intensity | None = Field(None, description="preset strength (default medium)")
    speed: float | None = Field(
        None, ge=MIN_HIT_SPEED, le=MAX_HIT_SPEED, description="mallet speed at launch, m/s"
    )
    impulse: float | None = Field(
        None, ge=MIN_HIT_IMPULSE, le=MAX_HIT_IMPULSE, description="impulse of the hit, N·s"
    )
    point: Vector3 | None = Field(None, description="point on the link, world frame, m")
    direction: Vector3 | None = Field(None, description="direction of travel, world frame")
    at: float | None = Field(None, ge=0, description="session time of the launch, s (default now)")
    mode: HitMode | None = Field(
        None, description="a physical mallet (default) or a repeatable force pulse"
    )

    def to_spec(self) -> HitSpec:
        d = self.model_dump()
        return hit_spec(d.pop("link"), **d)


class HitResponse(_Response):
    hit_id: int
    t: float = Field(description="session time of the launch, s")


class MotionRequest(_Request):
    """Either a motion preset by `name` or joint `targets` (name → rad)."""

    name: Name | None = None
    targets: Annotated[dict[Name, float], Field(max_length=64)] | None = Field(
        None, description="joint name → target position, rad"
    )

    @model_validator(mode="after")
    def _one_of(self) -> MotionRequest:
        if (self.name is None) == (self.targets is None):
            raise ValueError("give exactly one of 'name' (a motion) or 'targets' (joint → rad)")
        return self


class MotionResponse(_Response):
    motion: str | None = None
    targets: dict[str, float] | None = None


class PlannedRequest(_Request):
    joints: list[Annotated[int, Field(ge=0, le=MAX_INT)]] = Field(
        min_length=1, max_length=64, description="THORMANG3 joint IDs"
    )
    duration: float = Field(gt=0, le=MAX_PLANNED_DURATION, description="s from now")


class PlannedResponse(_Response):
    joints: list[int]
    t_start: float = Field(description="session time, s")
    t_end: float = Field(description="session time, s")


class StopClearResponse(_Response):
    cleared: bool = Field(description="a stop was latched and is now cleared")
    t: float = Field(description="session time, s")


class ErrorResponse(BaseModel):
    detail: Any = Field(description="a message, or a list of {loc, msg, type} naming fields")


class GcHealth(_Response):
    collections: int = Field(description="garbage collections since the loop started")
    pause_ms_max: float = Field(description="the longest of the last 60 s, ms (the GIL held)")
    frozen: int = Field(description="start-up objects kept out of the collector's reach")


class HealthResponse(_Response):
    status: Literal["ok", "stopped"]
    source: str = Field(description="sim, replay or robot")
    t: float = Field(description="session time of the newest cycle, s")
    cycle_hz: float = Field(description="control cycles per second (wall clock)")
    compute_ms: dict[str, float] = Field(description="per-cycle compute, ms: median, p99, max")
    overruns: int = Field(description="cycles that missed their deadline since start")
    overruns_per_min: float
    policy: Policy
    stop_latched: bool
    stream_clients: int
    stream_dropped: int = Field(description="stream messages dropped for slow clients")
    errors: int = Field(description="cycles that failed (the loop carried on)")
    gc: GcHealth


class RobotJoint(_Response):
    id: int
    name: str
    servo: str
    link: str
    chain: str
    limits: dict[str, float] = Field(description="lower, upper (rad), velocity (rad/s)")


class RobotResponse(_Response):
    name: str
    joints: list[RobotJoint]
    links: list[str]
    chains: dict[str, list[str]]
    motions: list[str]


class StateJoint(_Response):
    id: int
    name: str
    position: float | None = Field(description="rad")
    velocity: float | None = Field(description="rad/s")
    torque: float | None = Field(description="N·m")
    desired: float | None = Field(description="rad")
    values: list[float | None] = Field(
        description="position change (rad), tracking error (rad), torque slope (N·m/s)"
    )
    thresholds: list[float | None] = Field(description="MAM (rad), dP_max (rad), S_max (N·m/s)")
    conditions: list[bool]
    collision: bool
    fault: bool
    ranges: list[float | None] = Field(
        description="max − min over the window: position (rad), velocity (rad/s), torque (N·m)"
    )
    excess_torque: float | None = Field(description="N·m")
    residual: float | None = Field(
        default=None, description="momentum residual, N·m (0 in mode 'conditions')"
    )
    residual_flag: bool = Field(default=False, description="|residual| over residual_limit")
    residual_limit: float | None = Field(
        default=None,
        description="this cycle's limit on |residual|, N·m: margin · threshold, or the "
        "adaptive limit below it (0 in mode 'conditions')",
    )


class StateResponse(_Response):
    t: float = Field(description="session time, s")
    cycle: int
    ready: bool
    collision: bool
    collided: list[int] = Field(description="IDs of the joints flagged this cycle")
    joints: list[StateJoint]


class EventJointResponse(_Response):
    id: int
    t_first: float = Field(description="session time the joint was first flagged, s")
    conditions: list[bool] = Field(description="condition bits at the first flag")
    residual: bool = Field(
        default=False, description="the momentum residual flagged the joint at its first flag"
    )
    planned: bool


class EventResponse(_Response):
    event_id: int
    t_start: float = Field(description="session time, s")
    t_end: float | None = Field(description="session time, s; null while open")
    open: bool
    planned: bool
    hit_id: int | None = Field(description="the matched hit, if any")
    joints: list[EventJointResponse]


class HitRecordResponse(_Response):
    hit_id: int
    link: str
    t_contact: float | None = Field(description="first contact, session time, s")
    peak_force: float = Field(description="N")
    impulse: float = Field(description="N·s")
    event_id: int | None = Field(None, description="the first event matched to the hit")
    flagged: bool | None = Field(
        None,
        description="true once an event matched the hit; false once its matching window "
        "(match_window + 0.5 s after contact) passed without one: no joint flagged it; "
        "null before that or without contact",
    )
