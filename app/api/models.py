"""Request and response bodies of the HTTP API (pydantic).

Requests forbid unknown fields and non-finite numbers, so a typo is answered
422 naming the field instead of being silently ignored.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = [
    "ConfigUpdate",
    "HitRequest",
    "HitResponse",
    "MotionRequest",
    "PlannedRequest",
    "PlannedResponse",
    "StopClearResponse",
]

Vector3 = tuple[float, float, float]


class _Request(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class HitRequest(_Request):
    """A virtual mallet hit. `speed` (m/s) or `impulse` (N·s) override `intensity`."""

    link: str = Field(description="the link (MuJoCo body) to hit, e.g. r_arm_wr_p_link")
    intensity: Literal["light", "medium", "hard"] | None = None
    speed: float | None = Field(None, gt=0, description="mallet speed at launch, m/s")
    impulse: float | None = Field(None, gt=0, description="impulse of the hit, N·s")
    point: Vector3 | None = Field(None, description="point on the link, world frame, m")
    direction: Vector3 | None = Field(None, description="direction of travel, world frame")
    at: float | None = Field(None, ge=0, description="session time of the launch, s (default now)")
    mode: Literal["mallet", "pulse"] | None = Field(
        None, description="a physical mallet (default) or a repeatable force pulse"
    )


class HitResponse(BaseModel):
    hit_id: int
    t: float = Field(description="session time of the launch, s")


class MotionRequest(_Request):
    """Either a motion preset by `name` or joint `targets` (name → rad)."""

    name: str | None = None
    targets: dict[str, float] | None = None

    @model_validator(mode="after")
    def _one_of(self) -> MotionRequest:
        if (self.name is None) == (self.targets is None):
            raise ValueError("give exactly one of 'name' (a motion) or 'targets' (joint → rad)")
        return self


class PlannedRequest(_Request):
    joints: list[int] = Field(min_length=1, description="THORMANG3 joint IDs")
    duration: float = Field(gt=0, description="s from now")


class PlannedResponse(BaseModel):
    joints: list[int]
    t_start: float
    t_end: float


class StopClearResponse(BaseModel):
    cleared: bool = Field(description="a stop was latched and is now cleared")
    t: float


class ConfigUpdate(_Request):
    """A partial `PUT /api/config` body: detector settings (shared spec §2-3) and reaction."""

    window: int | None = None
    hampel_window: int | None = None
    n_sigmas: float | None = None
    fill: Literal["linear", "clip"] | None = None
    update: Literal["block", "sliding"] | None = None
    fusion: Literal["all", "any", "majority"] | None = None
    scale: Vector3 | None = None
    floor: Vector3 | None = None
    policy: Literal["monitor", "hold", "stop"] | None = None
    hold_time: float | None = Field(None, gt=0, description="s a chain stays held (policy hold)")

    def changes(self) -> dict[str, Any]:
        return self.model_dump(exclude_unset=True)
