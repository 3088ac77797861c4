"""Shared plumbing of the per-client controls: gating, errors, notifications."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any, Literal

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


def parse_number(text: str, kind: Literal["int", "float"]) -> int | float:
    """The number typed in a setting's text input. ValueError naming what was typed for
    anything else: no number, not finite, or not whole where the setting counts."""
    t = str(text).strip()
    if not t:
        raise ValueError("empty: type a number")
    try:
        x = float(t)
    except ValueError:
        raise ValueError(f"{t!r} is not a number") from None
    if not math.isfinite(x):
        raise ValueError(f"must be a finite number, got {t!r}")
    if kind == "int":
        if not x.is_integer():
            raise ValueError(f"must be a whole number, got {t!r}")
        return int(x)
    return x


def show_number(v: Any) -> str:
    """A setting's value as its text input shows it (floats in their shortest exact form)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise TypeError(f"not a number: {v!r}")
    return str(v) if isinstance(v, int) else repr(float(v))
