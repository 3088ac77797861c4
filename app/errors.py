"""Errors the session raises to its callers (the API maps them to status codes)."""

from __future__ import annotations

__all__ = ["InvalidInput", "LoopNotRunning", "NotAvailable"]


class InvalidInput(ValueError):
    """Bad input to a command; `field` names the offending field (HTTP 422)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


class NotAvailable(ValueError):
    """The command cannot work with this session's source, e.g. a hit while replaying
    (HTTP 409). A `ValueError`, as `web.protocol.MonitorBackend` promises for refusals."""


class LoopNotRunning(RuntimeError):
    """The session loop is not running or did not answer in time (HTTP 503)."""
