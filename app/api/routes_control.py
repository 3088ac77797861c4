"""Commands: settings, hits, teleoperation, planned contact, protective stop (token-gated).

Each route turns its validated body into the session's typed command and names the
sender (`api:HOST:PORT`) for the operator log.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request

from app.api.deps import COMMAND_ERRORS, Protected, SessionDep
from app.api.models import (
    ConfigResponse,
    ConfigUpdate,
    HitRequest,
    HitResponse,
    MotionRequest,
    MotionResponse,
    NoFields,
    PlannedRequest,
    PlannedResponse,
    StopClearResponse,
    config_changes,
)

router = APIRouter(prefix="/api", tags=["control"])


def sender_of(request: Request) -> str:
    client = request.client
    return f"api:{client.host}:{client.port}" if client else "api"


# Plain `def`: these wait (at most a control cycle) for the loop to apply them, so they run
# on the threadpool rather than on the event loop.
@router.put(
    "/config", dependencies=Protected, response_model=ConfigResponse, responses=COMMAND_ERRORS
)
def put_config(body: ConfigUpdate, session: SessionDep, request: Request) -> dict[str, Any]:
    """Change some settings live (merged into those in force, validated as a whole);
    answers the settings now in force."""
    return session.set_config(config_changes(body), sender=sender_of(request))


@router.post("/hits", dependencies=Protected, responses=COMMAND_ERRORS)
def post_hit(body: HitRequest, session: SessionDep, request: Request) -> HitResponse:
    """Launch the virtual mallet (simulator only: 409 on another source)."""
    return HitResponse(**session.launch_hit(body.to_spec(), sender=sender_of(request)))


@router.post("/motion", dependencies=Protected, responses=COMMAND_ERRORS)
def post_motion(body: MotionRequest, session: SessionDep, request: Request) -> MotionResponse:
    """Run a motion preset (`name`) or move joints to `targets` (rad)."""
    if body.name is not None:
        session.set_motion(body.name, sender=sender_of(request))
        return MotionResponse(motion=body.name)
    session.set_targets(body.targets or {}, sender=sender_of(request))
    return MotionResponse(targets=body.targets)


@router.post("/planned", dependencies=Protected, responses=COMMAND_ERRORS)
def post_planned(body: PlannedRequest, session: SessionDep, request: Request) -> PlannedResponse:
    """Declare expected contact on `joints` for `duration` s: reported, not stopped."""
    return PlannedResponse(
        **session.declare_planned(body.joints, body.duration, sender=sender_of(request))
    )


@router.post("/stop/clear", dependencies=Protected, responses=COMMAND_ERRORS)
def post_stop_clear(
    session: SessionDep, request: Request, body: NoFields | None = None
) -> StopClearResponse:
    """Clear a latched protective stop."""
    return StopClearResponse(**session.clear_stop(sender=sender_of(request)))
