"""Recording: start/stop (token-gated, through the session's command queue as "recording"
commands), the status, the list of recordings and their download by name.

A download name must be a plain file name of a listed recording (`*.mcap`, no
directory part): anything else is refused with 422 (bad name) or 404 (unknown).
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import FileResponse
from pydantic import BaseModel, Field

from app.api.deps import COMMAND_ERRORS, Protected, SessionDep
from app.api.models import NoFields
from app.api.routes_control import sender_of
from app.errors import InvalidInput

router = APIRouter(prefix="/api", tags=["recording"])


class RecordingStatus(BaseModel):
    """The recording being written (`active`), else the last one (`file` None before any)."""

    active: bool
    dir: str = Field(description="the directory recordings are written to")
    file: str | None = Field(description="file name of the current or last recording")
    duration: float = Field(description="s of session time recorded")
    bytes: int = Field(description="bytes on disk at the last flush (about once a second)")
    cycles: int = Field(description="control cycles written")
    dropped: int = Field(description="cycles and actions dropped: the disk could not keep up")
    queued: int = Field(0, description="cycles waiting for the writer thread")
    complete: bool = Field(description="the file is finished (summary and index written)")
    error: str | None = Field(description="why writing failed, if it did")


class RecordingEntry(BaseModel):
    name: str
    size: int = Field(description="bytes")
    duration: float | None = Field(description="s; None when unknown (an unfinished file)")
    complete: bool = Field(description="finished with an index; False: cut (recover it) or active")
    active: bool = Field(description="being recorded now")


@router.get("/recording", response_model=RecordingStatus)
async def recording_status(session: SessionDep) -> dict[str, Any]:
    """The recording in progress (or the last one): file, duration, size, drops."""
    return session.recording_status()


# Plain `def`: they wait (a cycle; the stop also for the file to be finished) on the pool.
@router.post(
    "/recording/start",
    dependencies=Protected,
    response_model=RecordingStatus,
    responses=COMMAND_ERRORS,
)
def recording_start(
    session: SessionDep, request: Request, body: NoFields | None = None
) -> dict[str, Any]:
    """Start recording to a new file (named by UTC time); 409 if already recording."""
    return session.start_recording(sender=sender_of(request))


@router.post(
    "/recording/stop",
    dependencies=Protected,
    response_model=RecordingStatus,
    responses=COMMAND_ERRORS,
)
def recording_stop(
    session: SessionDep, request: Request, body: NoFields | None = None
) -> dict[str, Any]:
    """Stop recording; answers once the file is finished. 409 if not recording."""
    return session.stop_recording(sender=sender_of(request))


@router.get("/recordings", response_model=list[RecordingEntry])
def recordings(session: SessionDep) -> list[dict[str, Any]]:
    """The recordings in the recording directory, newest first."""
    return session.recordings()


@router.get(
    "/recordings/{name}",
    response_class=FileResponse,
    responses={
        200: {"content": {"application/octet-stream": {}}, "description": "the MCAP file"},
        404: {"description": "no such recording"},
        409: {"description": "the recording is still being written"},
        422: {"description": "not a recording name (a plain *.mcap file name)"},
    },
)
def recording_download(name: str, session: SessionDep) -> FileResponse:
    """Download a recording by its name (from `GET /api/recordings`)."""
    try:
        path = session.recorder.path_of(name)
    except InvalidInput as e:
        raise HTTPException(
            422, detail=[{"loc": ["path", "name"], "msg": str(e), "type": "value_error"}]
        ) from None
    except LookupError as e:
        raise HTTPException(404, detail=str(e)) from None
    return FileResponse(path, media_type="application/octet-stream", filename=path.name)
