"""The HTTP API: `create_app(session, settings)` builds the FastAPI application.

Routers per area: `routes_state` (reads), `routes_control` (commands, token-gated),
`routes_stream` (WebSocket), `routes_recording`. `guard.RequestGuard` wraps the whole
application (body size, Host, Origin, content type) before anything is parsed.
"""

from __future__ import annotations

import re
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from app.api import (
    routes_control,
    routes_obstacles,
    routes_recording,
    routes_replay,
    routes_state,
    routes_stream,
)
from app.api.deps import TokenThrottle
from app.api.docs import install_offline_docs
from app.api.guard import RequestGuard
from app.errors import Busy, InvalidInput, LoopNotRunning, NotAvailable
from app.session import Session
from app.settings import AppSettings

__all__ = ["create_app"]

_MAX_MSG = 300  # characters of one error message
_MAX_ERRORS = 10  # validation errors reported per request


def create_app(session: Session, settings: AppSettings | None = None) -> FastAPI:
    """The API for a running `session`. The app does not own it: the caller closes it."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("jointguard")
    except PackageNotFoundError:
        v = "0"
    settings = settings or session.settings
    app = FastAPI(
        title="jointguard",
        version=v,
        description="Collision monitor of a position-controlled humanoid from its joint signals.",
    )
    app.state.session = session
    app.state.settings = settings
    app.state.token_throttle = TokenThrottle()
    for module in (
        routes_state,
        routes_control,
        routes_stream,
        routes_recording,
        routes_replay,
        routes_obstacles,
    ):
        app.include_router(module.router)
    _add_error_handlers(app)
    install_offline_docs(app)  # /docs and /redoc from local assets, no CDN
    app.add_middleware(RequestGuard, bind_host=settings.host, allow_hosts=settings.allow_hosts)
    return app


def _validation_item(err: dict) -> dict:
    """One FastAPI validation error in our shape. Broken JSON is reported at `body` with
    its position in the message (FastAPI puts the character offset where a field goes)."""
    loc = [str(p)[:64] for p in err.get("loc", ())][:8]
    msg = str(err.get("msg", ""))
    if err.get("type") == "json_invalid" and len(loc) == 2:
        reason = str((err.get("ctx") or {}).get("error", ""))
        msg = f"{msg} at character {loc[1]}" + (f": {reason}" if reason else "")
        loc = loc[:1]
    return {"loc": loc, "msg": _trim(msg), "type": err.get("type", "value_error")}


def _trim(text: str) -> str:
    return text if len(text) <= _MAX_MSG else text[: _MAX_MSG - 3] + "..."


def _loc(field: str) -> list[str | int]:
    """`targets.name`, `joints[2]` as FastAPI spells locations: `["targets", "name"]`,
    `["joints", 2]`."""
    out: list[str | int] = []
    for part in field.split("."):
        m = re.fullmatch(r"(.*?)((?:\[\d+\])+)", part)
        if m is None:
            out.append(part)
            continue
        out.append(m.group(1))
        out += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    return out


def _detail(loc: list[Any], msg: str, kind: str = "value_error") -> list[dict[str, Any]]:
    return [{"loc": loc, "msg": _trim(msg), "type": kind}]


def _add_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(RequestValidationError)
    async def validation(_: Request, e: RequestValidationError) -> JSONResponse:
        # FastAPI's shape, without `input`/`ctx`: an error never echoes what was sent.
        errors = e.errors()
        detail = [_validation_item(err) for err in errors[:_MAX_ERRORS]]
        return JSONResponse({"detail": detail}, status_code=422)

    @app.exception_handler(InvalidInput)
    async def invalid(_: Request, e: InvalidInput) -> JSONResponse:
        # The same shape as FastAPI's own validation errors, so clients parse one format.
        return JSONResponse({"detail": _detail(["body", *_loc(e.field)], str(e))}, 422)

    @app.exception_handler(NotAvailable)
    async def not_available(_: Request, e: NotAvailable) -> JSONResponse:
        return JSONResponse({"detail": _trim(str(e))}, status_code=409)

    @app.exception_handler(ValueError)
    async def value_error(_: Request, e: ValueError) -> JSONResponse:
        return JSONResponse({"detail": _detail(["body"], str(e))}, status_code=422)

    @app.exception_handler(Busy)
    async def busy(_: Request, e: Busy) -> JSONResponse:
        return JSONResponse(
            {"detail": _trim(str(e))}, status_code=429, headers={"Retry-After": "1"}
        )

    @app.exception_handler(LoopNotRunning)
    async def not_running(_: Request, e: LoopNotRunning) -> JSONResponse:
        return JSONResponse({"detail": _trim(str(e))}, status_code=503)
