"""`WS /api/stream[?every=N]`: one `GET /api/state` object per cycle (or every Nth cycle).

Each client has a bounded queue that drops its oldest cycles when the client
falls behind, so a slow client loses messages, never slows the loop.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import Annotated

from fastapi import APIRouter, Query, WebSocket, WebSocketDisconnect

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


@router.websocket("/stream")
async def stream(
    ws: WebSocket,
    session: SessionDep,
    every: Annotated[int, Query(ge=1, le=100000)] = 1,
) -> None:
    try:
        q = session.stream.subscribe(every)
    except Busy as e:
        # 1013 "try again later", before accepting: a refused client costs nothing.
        await ws.close(code=1013, reason=str(e)[:120])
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
