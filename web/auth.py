"""Who may act: per-client authorisation against the operator token."""

from __future__ import annotations

import hmac
import threading


class Access:
    """Authorised viser client ids. With no token every client is an operator;
    with a token a client becomes one only after `try_unlock` with it."""

    def __init__(self, token: str | None) -> None:
        self._token = token
        self._ok: set[int] = set()
        self._lock = threading.Lock()

    @property
    def required(self) -> bool:
        return self._token is not None

    def allowed(self, client_id: int | None) -> bool:
        """True if `client_id` may hit, teleoperate or change settings."""
        if client_id is None:
            return False
        if self._token is None:
            return True
        with self._lock:
            return client_id in self._ok

    def try_unlock(self, client_id: int, token: str) -> bool:
        if self._token is None:
            return True
        if not hmac.compare_digest(token.encode(), self._token.encode()):
            return False
        with self._lock:
            self._ok.add(client_id)
        return True

    def forget(self, client_id: int) -> None:
        with self._lock:
            self._ok.discard(client_id)
