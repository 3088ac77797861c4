"""Dependencies shared by the routers: the session, the settings and the token check.

Both come from `app.state` (set by `create_app`), so tests can swap either with
`app.dependency_overrides`.
"""

from __future__ import annotations

import secrets
from typing import Annotated

from fastapi import Depends, Header, HTTPException
from starlette.requests import HTTPConnection

from app.session import Session
from app.settings import AppSettings

__all__ = ["SessionDep", "SettingsDep", "get_session", "get_settings", "require_token"]

TOKEN_HEADER = "X-Jointguard-Token"


def get_session(conn: HTTPConnection) -> Session:
    return conn.app.state.session


def get_settings(conn: HTTPConnection) -> AppSettings:
    return conn.app.state.settings


SessionDep = Annotated[Session, Depends(get_session)]
SettingsDep = Annotated[AppSettings, Depends(get_settings)]


def require_token(
    settings: SettingsDep,
    authorization: Annotated[str | None, Header()] = None,
    x_jointguard_token: Annotated[str | None, Header()] = None,
) -> None:
    """With `settings.token` set, a mutating request must carry it (401 otherwise)."""
    expected = settings.token
    if expected is None:
        return
    given = x_jointguard_token
    if given is None and authorization is not None:
        scheme, _, value = authorization.partition(" ")
        if scheme.lower() == "bearer":
            given = value.strip()
    if given is None or not secrets.compare_digest(given.encode(), expected.encode()):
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
