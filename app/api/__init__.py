"""The HTTP API: `create_app(session, settings)` builds the FastAPI application.

Routers per area: `routes_state` (reads), `routes_control` (commands, token-gated),
`routes_stream` (WebSocket), `routes_recording` (501 for now).
"""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse

from app.api import routes_control, routes_recording, routes_state, routes_stream
from app.errors import InvalidInput, LoopNotRunning, NotAvailable
from app.session import Session
from app.settings import AppSettings

__all__ = ["create_app"]


def create_app(session: Session, settings: AppSettings | None = None) -> FastAPI:
    """The API for a running `session`. The app does not own it: the caller closes it."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("jointguard")
    except PackageNotFoundError:
        v = "0"
    app = FastAPI(
        title="jointguard",
        version=v,
        description="Collision monitor of a position-controlled humanoid from its joint signals.",
    )
    app.state.session = session
    app.state.settings = settings or session.settings
    for module in (routes_state, routes_control, routes_stream, routes_recording):
        app.include_router(module.router)
    _add_error_handlers(app)
    return app


def _add_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(InvalidInput)
    async def invalid(_: Request, e: InvalidInput) -> JSONResponse:
        # The same shape as FastAPI's own validation errors, so clients parse one format.
        loc = ["body", *e.field.split(".")]
        detail = [{"loc": loc, "msg": str(e), "type": "value_error"}]
        return JSONResponse({"detail": detail}, status_code=422)

    @app.exception_handler(ValueError)
    async def value_error(_: Request, e: ValueError) -> JSONResponse:
        detail = [{"loc": ["body"], "msg": str(e), "type": "value_error"}]
        return JSONResponse({"detail": detail}, status_code=422)

    @app.exception_handler(NotAvailable)
    async def not_available(_: Request, e: NotAvailable) -> JSONResponse:
        return JSONResponse({"detail": str(e)}, status_code=409)

    @app.exception_handler(LoopNotRunning)
    async def not_running(_: Request, e: LoopNotRunning) -> JSONResponse:
        return JSONResponse({"detail": str(e)}, status_code=503)
