"""Loop health: cycle rate, compute time per cycle (median, p99), overruns.

`record` runs on the loop thread (three array stores); `snapshot` runs on
whichever thread asks and does the statistics there.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

__all__ = ["LoopHealth"]


class LoopHealth:
    """Rolling statistics over the last `window` cycles (wall-clock seconds)."""

    def __init__(self, window: int = 1000) -> None:
        self._compute = np.zeros(window)
        self._stamp = np.zeros(window)
        self._n = 0
        self.overruns = 0
        self.errors = 0
        self.last_error: str | None = None
        self._started = time.monotonic()

    def record(self, stamp: float, compute: float, overrun: bool) -> None:
        """One cycle: its start `stamp` (monotonic s), `compute` time (s), and whether it
        missed its deadline."""
        i = self._n % self._compute.size
        self._compute[i] = compute
        self._stamp[i] = stamp
        self._n += 1
        if overrun:
            self.overruns += 1

    def error(self, message: str) -> None:
        self.errors += 1
        self.last_error = message

    @property
    def cycles(self) -> int:
        return self._n

    def snapshot(self) -> dict[str, Any]:
        """`cycle_hz`, `compute_ms` (median, p99, max over the window), overruns (total and
        per minute of wall time), cycles, errors."""
        n = min(self._n, self._compute.size)
        compute = self._compute[:n].copy()
        stamps = np.sort(self._stamp[:n])
        hz = (n - 1) / (stamps[-1] - stamps[0]) if n > 1 and stamps[-1] > stamps[0] else 0.0
        minutes = max(time.monotonic() - self._started, 1e-9) / 60.0
        if n:
            med, p99, mx = np.percentile(compute, [50, 99, 100]) * 1e3
        else:
            med = p99 = mx = 0.0
        return {
            "cycle_hz": float(hz),
            "compute_ms": {"median": float(med), "p99": float(p99), "max": float(mx)},
            "overruns": self.overruns,
            "overruns_per_min": self.overruns / minutes,
            "cycles": self._n,
            "window": n,
            "errors": self.errors,
            "last_error": self.last_error,
        }
