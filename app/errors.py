"""Errors the session raises to its callers (the API maps them to status codes)."""

from __future__ import annotations

__all__ = [
    "Busy",
    "InvalidInput",
    "LoopNotRunning",
    "NotAvailable",
    "StopLatched",
]


class InvalidInput(ValueError):
    """Bad input to a command; `field` names the offending field (HTTP 422)."""

    def __init__(self, field: str, message: str) -> None:
        # A package's own message often names the field already ("window must be ...").
        named = message.startswith((f"{field} ", f"{field}:", f"{field}["))
        super().__init__(message if named else f"{field}: {message}")
        self.field = field
        self.message = message


class NotAvailable(ValueError):
    """The command cannot work with this session's source, e.g. a hit while replaying
    (HTTP 409). A `ValueError`, as `web.protocol.MonitorBackend` promises for refusals."""


class StopLatched(NotAvailable):
    """A protective stop is latched: motions and joint targets are refused until an
    operator clears it (HTTP 409, like every `NotAvailable`)."""


class LoopNotRunning(RuntimeError):
    """The session loop is not running or did not answer in time (HTTP 503)."""


class Busy(RuntimeError):
    """Too much is waiting (the command queue, hits in flight, a rate limit): the command was
    refused, nothing changed, and the same command may succeed shortly (HTTP 429)."""
