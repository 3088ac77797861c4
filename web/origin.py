"""Refuse the viser WebSocket to pages of other origins.

viser serves its page and its WebSocket on one port and accepts a socket from
any origin, so any web page the operator visits could connect and act (a click
from it lands a hit). viser has no option for this; its server is
`websockets.asyncio.server.serve(..., process_request=...)`, so while the
viewer's server is created we wrap that call and put an Origin check in front
of viser's own request handler: a browser page whose `Origin` is not one of
this machine's names (loopback, or the host the view was bound to) gets HTTP
403 before the handshake. Clients that send no Origin (scripts) are let in.
"""

from __future__ import annotations

import contextlib
import http
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import Any
from urllib.parse import urlsplit

import websockets.asyncio.server
from websockets.datastructures import Headers
from websockets.http11 import Response

__all__ = ["LOOPBACK_HOSTS", "origin_allowed", "refuse_foreign_origins"]

LOOPBACK_HOSTS = frozenset({"127.0.0.1", "localhost", "::1"})
_lock = threading.Lock()


def origin_allowed(origin: str | None, allowed: Iterable[str]) -> bool:
    """True for no Origin (not a browser page) or one whose host name is in `allowed`."""
    if origin is None:
        return True
    if origin == "null":
        return False
    return (urlsplit(origin).hostname or "").lower() in set(allowed)


def _guarded(inner: Callable[..., Any] | None, allowed: frozenset[str]) -> Callable[..., Any]:
    def process_request(connection: Any, request: Any) -> Any:
        if request.headers.get("Upgrade", "").lower() == "websocket" and not origin_allowed(
            request.headers.get("Origin"), allowed
        ):
            body = b"this 3D view accepts connections from its own pages only\n"
            headers = Headers({"Content-Type": "text/plain", "Content-Length": str(len(body))})
            return Response(http.HTTPStatus.FORBIDDEN, "Forbidden", headers, body)
        return inner(connection, request) if inner is not None else None

    return process_request


@contextlib.contextmanager
def refuse_foreign_origins(bind_host: str, extra_hosts: Iterable[str] = ()) -> Iterator[None]:
    """Within this block, WebSocket servers started with `websockets.asyncio.server.serve`
    refuse foreign origins (create the `viser.ViserServer` inside it)."""
    allowed = frozenset(LOOPBACK_HOSTS | {h.lower() for h in extra_hosts} | {bind_host.lower()})
    with _lock:
        original = websockets.asyncio.server.serve

        def serve(*args: Any, **kwargs: Any) -> Any:
            kwargs["process_request"] = _guarded(kwargs.get("process_request"), allowed)
            return original(*args, **kwargs)

        websockets.asyncio.server.serve = serve  # type: ignore[assignment,misc]
        try:
            yield
        finally:
            websockets.asyncio.server.serve = original  # type: ignore[misc]
