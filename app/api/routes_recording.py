"""Recording endpoints of interfaces.md: answered 501 until the recordings issue lands."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException

router = APIRouter(prefix="/api", tags=["recording"])

_MESSAGE = (
    "recording is not available in this version of jointguard (it comes with the MCAP "
    "recordings issue)"
)


def _not_yet() -> None:
    raise HTTPException(status_code=501, detail=_MESSAGE)


@router.post("/recording/start")
async def recording_start() -> None:
    _not_yet()


@router.post("/recording/stop")
async def recording_stop() -> None:
    _not_yet()


@router.get("/recordings")
async def recordings() -> None:
    _not_yet()


@router.get("/recordings/{name}")
async def recording(name: str) -> None:
    _not_yet()
