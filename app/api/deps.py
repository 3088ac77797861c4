"""Dependencies shared by the routers: the session, the settings and the token check.

Both come from `app.state` (set by `create_app`), so tests can swap either with
`app.dependency_overrides`. The token is declared as two OpenAPI security schemes
(`Authorization: Bearer` and the `X-Jointguard-Token` header). Wrong tokens are
answered ever more slowly, so guessing one is impractical.
"""

from __future__ import annotations

import asyncio
import secrets
import threading
import time
from typing import Annotated, Any

from fastapi import Depends, HTTPException
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer
from starlette.requests import HTTPConnection

from app.api.models import ErrorResponse
from app.session import Session
from app.settings import AppSettings

__all__ = [
    "COMMAND_ERRORS",
    "Protected",
    "SessionDep",
    "SettingsDep",
    "TokenThrottle",
    "get_session",
    "get_settings",
    "require_token",
]

TOKEN_HEADER = "X-Jointguard-Token"

_bearer = HTTPBearer(auto_error=False, description="the session token (--token)")
_header = APIKeyHeader(name=TOKEN_HEADER, auto_error=False, description="the session token")


def _error(description: str) -> dict[str, Any]:
    return {"model": ErrorResponse, "description": description}


#: What a command route may answer besides 200 (listed in /openapi.json).
COMMAND_ERRORS: dict[int | str, dict[str, Any]] = {
    401: _error("a token is required (--token) and was missing or wrong"),
    403: _error("a cross-site request (Origin or Sec-Fetch-Site) was refused"),
    409: _error("the source cannot do this (e.g. a hit while replaying)"),
    413: _error("the request body is too large"),
    415: _error("the body is not application/json"),
    422: _error("bad input: `detail[].loc` names the field"),
    429: _error("too much is waiting (commands, hits in flight, rate); nothing changed"),
    503: _error("the control loop is not running or did not answer in time"),
}


def get_session(conn: HTTPConnection) -> Session:
    return conn.app.state.session


def get_settings(conn: HTTPConnection) -> AppSettings:
    return conn.app.state.settings


SessionDep = Annotated[Session, Depends(get_session)]
SettingsDep = Annotated[AppSettings, Depends(get_settings)]


class TokenThrottle:
    """Wrong tokens cost time: after `free` failures within `window` s, each further attempt
    waits `base · 2^(failures − free)` s, at most `cap` s, before it is answered."""

    def __init__(self, free: int = 5, base: float = 0.25, cap: float = 4.0, window: float = 60.0):
        self.free, self.base, self.cap, self.window = free, base, cap, window
        self._failures: list[float] = []
        self._lock = threading.Lock()

    def delay(self) -> float:
        with self._lock:
            now = time.monotonic()
            self._failures = [t for t in self._failures if now - t < self.window]
            extra = len(self._failures) - self.free
        return 0.0 if extra < 0 else min(self.cap, self.base * 2.0**extra)

    def failed(self) -> None:
        with self._lock:
            self._failures.append(time.monotonic())
            del self._failures[:-1000]


async def require_token(
    conn: HTTPConnection,
    settings: SettingsDep,
    bearer: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)] = None,
    header: Annotated[str | None, Depends(_header)] = None,
) -> None:
    """With `settings.token` set, a mutating request must carry it (401 otherwise)."""
    expected = settings.token
    if expected is None:
        return
    offered = [t for t in (header, bearer.credentials if bearer else None) if t is not None]
    if any(secrets.compare_digest(t.encode(), expected.encode()) for t in offered):
        return
    given = offered[0] if offered else None
    if given is not None:  # a guess (a request with no token is answered at once)
        throttle: TokenThrottle = conn.app.state.token_throttle
        wait = throttle.delay()
        throttle.failed()
        if wait:
            await asyncio.sleep(wait)  # on the event loop: costs no thread, blocks nothing
    raise HTTPException(
        status_code=401,
        detail=(
            "this endpoint changes the monitor and needs the session token: send "
            f"'Authorization: Bearer <token>' or '{TOKEN_HEADER}: <token>'"
            + ("" if given is None else " (the token given is wrong)")
        ),
        headers={"WWW-Authenticate": "Bearer"},
    )


Protected = [Depends(require_token)]
