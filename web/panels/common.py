"""Shared plumbing of the per-client controls: gating, errors, notifications."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import viser

from ..auth import Access
from ..protocol import ACTING_CLIENT

log = logging.getLogger("web")


def notify(client: viser.ClientHandle, title: str, body: str, *, error: bool = False) -> None:
    """Best-effort toast on one client (it may have gone away)."""
    try:
        client.add_notification(
            title, body, auto_close_seconds=6.0 if error else 3.0, color="red" if error else None
        )
    except Exception:  # a closed connection must not break the caller
        log.debug("notification to client %s failed", client.client_id, exc_info=True)


class Guard:
    """Runs operator actions for one client: refuses them without authorisation,
    shows a `ValueError` as a notification, and never lets an error escape
    into viser's callback threads."""

    def __init__(self, client: viser.ClientHandle, access: Access) -> None:
        self.client = client
        self.access = access

    def __call__(
        self,
        what: str,
        action: Callable[[], Any],
        *,
        on_error: Callable[[], None] | None = None,
        quiet: bool = False,
    ) -> bool:
        if not self.access.allowed(self.client.client_id):
            notify(
                self.client,
                "Read-only view",
                f"{what}: enter the operator token first.",
                error=True,
            )
            if on_error:
                _safe(on_error)
            return False
        acting = ACTING_CLIENT.set(self.client.client_id)
        try:
            action()
        except ValueError as e:
            notify(self.client, f"{what} refused", str(e), error=True)
            if on_error:
                _safe(on_error)
            return False
        except Exception as e:
            log.exception("%s failed", what)
            notify(self.client, f"{what} failed", f"{type(e).__name__}: {e}", error=True)
            if on_error:
                _safe(on_error)
            return False
        finally:
            ACTING_CLIENT.reset(acting)
        if not quiet:
            notify(self.client, what, "done")
        return True


def _safe(fn: Callable[[], None]) -> None:
    try:
        fn()
    except Exception:
        log.exception("error handler failed")


def from_user(event: viser.GuiEvent) -> bool:
    """True for a change made in a browser (assignments from the server have
    no client and must not echo back as commands)."""
    return event.client_id is not None
