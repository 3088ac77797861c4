"""`WS /api/stream[?every=N]`: one `GET /api/state` object per cycle (or every Nth cycle).

Each client has a bounded queue that drops its oldest cycles when the client
falls behind, so a slow client loses messages, never slows the loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import json

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from fastapi.responses import JSONResponse

from app.api.deps import SessionDep
from app.errors import Busy
from app.sinks import ClientQueue

router = APIRouter(prefix="/api", tags=["stream"])


async def _watch_client(ws: WebSocket, q: ClientQueue) -> None:
    """Read (and ignore) what the client sends, so that its close is seen at once."""
    try:
        while (await ws.receive())["type"] != "websocket.disconnect":
            pass
    finally:
        q.close()


#: Largest `every` (cycles between two messages).
MAX_EVERY = 100_000


def _every(raw: str) -> int | None:
    """`every` as a whole number in 1..MAX_EVERY, else None."""
    text = raw.strip()
    if not text.isdigit() or len(text) > 6:
        return None
    n = int(text)
    return n if 1 <= n <= MAX_EVERY else None


async def _deny(ws: WebSocket, status: int, detail: object, code: int) -> None:
    """Refuse the handshake with an HTTP `status` and `{"detail": ...}` where the server
    can send one (uvicorn: the ASGI denial-response extension), else close with `code`.
    Closing before accepting alone reads as a bare 403, like an Origin refusal."""
    try:
        await ws.send_denial_response(JSONResponse({"detail": detail}, status_code=status))
    except RuntimeError:  # the server has no denial responses
        await ws.close(code=code, reason=json.dumps(detail)[:120])


@router.websocket("/stream")
async def stream(ws: WebSocket, session: SessionDep, every: str = "1") -> None:
    n = _every(every)
    if n is None:
        msg = f"every must be a whole number from 1 to {MAX_EVERY}"
        detail = [{"loc": ["query", "every"], "msg": msg, "type": "value_error"}]
        await _deny(ws, 422, detail, code=1008)
        return
    try:
        q = session.stream.subscribe(n)
    except Busy as e:
        # Before accepting: a refused client costs nothing. 503 / 1013 "try again later".
        await _deny(ws, 503, str(e)[:120], code=1013)
        return
    await ws.accept()
    watcher = asyncio.create_task(_watch_client(ws, q))
    try:
        while (c := await q.get()) is not None:
            await ws.send_text(c.state_json())
            # Neither get() nor send_text() yields while data is ready and the socket takes
            # it: without this, a busy stream starves the event loop (no reads: a client's
            # close frame, or any other request, would wait).
            await asyncio.sleep(0)
        if not watcher.done():  # closed by the server, not by the client
            await ws.close(code=1001, reason="the monitor is shutting down")
    except (WebSocketDisconnect, RuntimeError):  # the client went away mid-send
        pass
    finally:
        session.stream.unsubscribe(q)
        watcher.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await watcher
