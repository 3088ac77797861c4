"""The API's outer guard (pure ASGI middleware): request size, Host, Origin, content type.

Runs before routing and before any body is parsed:

- a body over `max_body` bytes is answered 413 without reading further;
- the `Host` header must name this machine's loopback (or an allowed host) — a DNS
  rebinding page sends its own name and gets 421;
- a state-changing request (POST, PUT, PATCH, DELETE) or a WebSocket from a browser page
  of another origin (`Origin`, `Sec-Fetch-Site: cross-site`) gets 403, so no web page the
  operator visits can clear a stop or fire a hit, with or without a token;
- a state-changing body must be `application/json` (415): no simple-request CSRF through
  `text/plain` or forms.
"""

from __future__ import annotations

import json
from collections.abc import Awaitable, Callable, Iterable
from typing import Any
from urllib.parse import urlsplit

__all__ = ["LOOPBACK_HOSTS", "MAX_BODY", "RequestGuard", "host_allowed"]

MAX_BODY = 64 * 1024  # bytes; the largest legitimate body (a full settings object) is ~2 KB
LOOPBACK_HOSTS = frozenset({"127.0.0.1", "localhost", "::1"})
_MUTATING = frozenset({"POST", "PUT", "PATCH", "DELETE"})
_WILDCARD = frozenset({"0.0.0.0", "::", ""})

Scope = dict[str, Any]
Receive = Callable[[], Awaitable[dict[str, Any]]]
Send = Callable[[dict[str, Any]], Awaitable[None]]


def _hostname(value: str) -> str:
    """'127.0.0.1:8000' → '127.0.0.1', '[::1]:80' → '::1', 'http://x:1' → 'x'."""
    netloc = urlsplit(value).netloc if "//" in value else value
    return (urlsplit(f"//{netloc}").hostname or "").lower()


def host_allowed(host: str, allowed: Iterable[str]) -> bool:
    return _hostname(host) in allowed


class RequestGuard:
    """Wraps an ASGI app. `bind_host` is where the server listens: on a wildcard address
    any Host is accepted (the user asked for other interfaces) unless `allow_hosts` names
    them; Origin checks apply always."""

    def __init__(
        self,
        app: Any,
        bind_host: str = "127.0.0.1",
        allow_hosts: Iterable[str] = (),
        max_body: int = MAX_BODY,
    ) -> None:
        self.app = app
        self.max_body = max_body
        extra = {h.lower() for h in allow_hosts}
        self.any_host = bind_host in _WILDCARD and not extra
        self.hosts = frozenset(LOOPBACK_HOSTS | extra | ({bind_host.lower()} - _WILDCARD))

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        host = headers.get("host", "")
        if not self.any_host and not host_allowed(host, self.hosts):
            return await _refuse(scope, send, 421, f"Host {host[:80]!r} is not this server's name")
        websocket = scope["type"] == "websocket"
        method = scope.get("method", "GET")
        if websocket or method in _MUTATING:
            reason = self._cross_site(headers, host)
            if reason:
                return await _refuse(scope, send, 403, reason)
        if websocket or method not in _MUTATING:
            return await self.app(scope, receive, send)
        length = headers.get("content-length")
        if length is not None and (not length.isdigit() or int(length) > self.max_body):
            return await _refuse(scope, send, 413, f"the body is larger than {self.max_body} bytes")
        body = bytearray()
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            body += message.get("body", b"")
            if len(body) > self.max_body:
                return await _refuse(
                    scope, send, 413, f"the body is larger than {self.max_body} bytes"
                )
            if not message.get("more_body", False):
                break
        ctype = headers.get("content-type", "").split(";")[0].strip().lower()
        if body and ctype != "application/json":
            return await _refuse(
                scope, send, 415, f"the body must be application/json, not {ctype[:60]!r}"
            )
        done = False

        async def replay() -> dict[str, Any]:
            nonlocal done
            if not done:
                done = True
                return {"type": "http.request", "body": bytes(body), "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    def _cross_site(self, headers: dict[str, str], host: str) -> str | None:
        if headers.get("sec-fetch-site") == "cross-site":
            return "cross-site requests may not change the monitor"
        origin = headers.get("origin")
        if origin is None:
            return None  # not sent by a browser page of another origin
        name = _hostname(origin)
        if origin == "null" or not (name in self.hosts or name == _hostname(host)):
            return f"requests from origin {origin[:80]!r} may not change the monitor"
        return None


async def _refuse(scope: Scope, send: Send, status: int, message: str) -> None:
    if scope["type"] == "websocket":
        # Refused before the handshake completes: the client sees an HTTP 403.
        await send({"type": "websocket.close", "code": 1008, "reason": message[:120]})
        return
    body = json.dumps({"detail": message}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", b"%d" % len(body)),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})
