"""Replay transport: `GET /api/replay` (the timeline) and `POST /api/replay` (token-gated).

Both answer 409 when the session's source is not a replay. A command goes through
the session's queue as a "replay" command, so it is logged like every other.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Request
from pydantic import BaseModel, Field

from app.api.deps import COMMAND_ERRORS, Protected, SessionDep
from app.api.models import _Request
from app.api.routes_control import sender_of
from recordings.replay import MAX_SPEED, MIN_SPEED, TransportAction

router = APIRouter(prefix="/api", tags=["replay"])

Speed = Annotated[float, Field(ge=MIN_SPEED, le=MAX_SPEED)] | Literal["max"]


class ReplayCommand(_Request):
    """A transport command. `t` (s, the recording's clock) only with "seek"; `speed`
    (× real time, or "max": as fast as possible) and `loop` with any action. Strict, as
    every request body: "5" is not a time, nor 1 a boolean."""

    action: TransportAction = Field(
        description="play, pause, step (one cycle, paused), seek (to t), set (speed/loop only)"
    )
    t: float | None = Field(None, description="seek target, s of the recording's clock")
    speed: Speed | None = Field(None, description=f"{MIN_SPEED}..{MAX_SPEED:g} or 'max'")
    loop: bool | None = None


class ReplayMarker(BaseModel):
    hit_id: int | None
    link: str | None
    t: float = Field(description="first contact (or launch, if it missed), s")
    contact: bool
    intensity: str | None = None


class ReplayStatus(BaseModel):
    """The timeline. Times in s of the recording's clock; `position` the cycle shown now."""

    file: str
    robot: str
    position: float
    start: float
    end: float
    duration: float
    cycle: int = Field(description="row of the recording shown now (-1 before the first)")
    n_cycles: int
    speed: float | Literal["max"]
    playing: bool
    loop: bool
    ended: bool
    recorded_flags: bool = Field(description="the file holds the flags its detector raised")
    hits: list[ReplayMarker]
    notes: list[str] = Field(description="fallbacks taken while reading the file")
    complete: bool = Field(description="False: the file was cut short and read to the cut")


@router.get("/replay", response_model=ReplayStatus, responses=COMMAND_ERRORS)
async def get_replay(session: SessionDep) -> dict[str, Any]:
    """Position, duration, speed, playing, loop, file and hit markers of the replay."""
    return session.replay_status()


@router.post(
    "/replay", dependencies=Protected, response_model=ReplayStatus, responses=COMMAND_ERRORS
)
def post_replay(body: ReplayCommand, session: SessionDep, request: Request) -> dict[str, Any]:
    """Play, pause, step, seek or set speed/loop; answers the timeline once applied."""
    return session.replay_control(
        body.action, t=body.t, speed=body.speed, loop=body.loop, sender=sender_of(request)
    )
