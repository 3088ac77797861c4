"""Commands: settings, hits, teleoperation, planned contact, protective stop (token-gated)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from app.api.deps import Protected, SessionDep
from app.api.models import (
    ConfigUpdate,
    HitRequest,
    HitResponse,
    MotionRequest,
    PlannedRequest,
    PlannedResponse,
    StopClearResponse,
)

router = APIRouter(prefix="/api", tags=["control"])


@router.get("/config", tags=["state"])
async def get_config(session: SessionDep) -> dict[str, Any]:
    """Detector settings (shared spec §2-3) and the reaction (`policy`, `hold_time`)."""
    return session.config()


# Plain `def`: these wait (at most a control cycle) for the loop to apply them, so they run
# on the threadpool rather than on the event loop.
@router.put("/config", dependencies=Protected)
def put_config(body: ConfigUpdate, session: SessionDep) -> dict[str, Any]:
    """Change some settings live; answers the settings now in force."""
    return session.set_config(body.changes())


@router.post("/hits", dependencies=Protected)
def post_hit(body: HitRequest, session: SessionDep) -> HitResponse:
    """Launch the virtual mallet (simulator only: 409 on another source)."""
    return HitResponse(**session.launch_hit(**body.model_dump()))


@router.post("/motion", dependencies=Protected)
def post_motion(body: MotionRequest, session: SessionDep) -> dict[str, Any]:
    """Run a motion preset (`name`) or move joints to `targets` (rad)."""
    if body.name is not None:
        session.set_motion(body.name)
        return {"motion": body.name}
    session.set_targets(body.targets or {})
    return {"targets": body.targets}


@router.post("/planned", dependencies=Protected)
def post_planned(body: PlannedRequest, session: SessionDep) -> PlannedResponse:
    """Declare expected contact on `joints` for `duration` s: reported, not stopped."""
    return PlannedResponse(**session.declare_planned(body.joints, body.duration))


@router.post("/stop/clear", dependencies=Protected)
def post_stop_clear(session: SessionDep) -> StopClearResponse:
    """Clear a latched protective stop."""
    return StopClearResponse(**session.clear_stop())
