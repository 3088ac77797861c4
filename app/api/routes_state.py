"""Reads: health, robot, the latest cycle, settings, hits, events (never need the token)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query
from fastapi.responses import Response

from app.api.deps import SessionDep
from app.api.models import (
    ConfigResponse,
    ErrorResponse,
    EventResponse,
    HealthResponse,
    HitRecordResponse,
    RobotResponse,
    StateResponse,
)

router = APIRouter(prefix="/api", tags=["state"])


@router.get("/health", response_model=HealthResponse)
async def health(session: SessionDep) -> dict[str, Any]:
    """`status`, `source`, `t` (session time, s), `cycle_hz`, compute time, overruns."""
    return session.health()


@router.get("/config", response_model=ConfigResponse)
async def get_config(session: SessionDep) -> dict[str, Any]:
    """Detector settings (shared spec §2-3) and the reaction (`policy`, `hold_time`)."""
    return session.config()


@router.get("/robot", response_model=RobotResponse)
async def robot(session: SessionDep) -> dict[str, Any]:
    """The joints (`id`, `name`, `servo`, `link`, `chain`, `limits` in rad) and link names."""
    return session.robot()


@router.get(
    "/state",
    response_class=Response,
    responses={
        200: {"model": StateResponse, "content": {"application/json": {}}},
        503: {"model": ErrorResponse, "description": "no control cycle has run yet"},
    },
)
async def state(session: SessionDep) -> Response:
    """The latest cycle: `t`, `ready`, per joint signals, values, thresholds and flags."""
    c = session.latest_cycle()
    if c is None:
        raise HTTPException(503, "no control cycle has run yet")
    # The cycle's JSON is built once and shared with the stream: not re-validated here.
    return Response(c.state_json(), media_type="application/json")


@router.get("/hits", response_model=list[HitRecordResponse])
async def hits(session: SessionDep) -> list[dict[str, Any]]:
    """Hits so far with ground truth: `hit_id`, `link`, `t_contact`, `peak_force`, `impulse`."""
    return session.hits()


@router.get("/events", response_model=list[EventResponse])
async def events(
    session: SessionDep,
    since: Annotated[float | None, Query(allow_inf_nan=False)] = None,
) -> list[dict[str, Any]]:
    """Collision events open at or after `since` (session time, s); all when omitted."""
    return session.events(since)
