"""Loop health: cycle rate, compute time per cycle (median, p99), overruns, and the
garbage collector's pauses (`GcPauses`).

`record` runs on the loop thread (three array stores); `snapshot` runs on
whichever thread asks and does the statistics there.
"""

from __future__ import annotations

import gc
import threading
import time
from collections import deque
from typing import Any

import numpy as np

__all__ = ["RECENT_S", "GcPauses", "LoopHealth", "freeze_startup_heap"]

RECENT_S = 60  # s of wall time the overrun rate is taken over
_frozen_count = 0  # objects frozen by `freeze_startup_heap`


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
        # Overruns per second of the last RECENT_S seconds (ring by whole second): the
        # per-minute rate is a recent one, not the session's average.
        self._second = np.full(RECENT_S, -1, dtype=np.int64)
        self._count = np.zeros(RECENT_S, dtype=np.int64)

    def record(self, stamp: float, compute: float, overrun: bool) -> None:
        """One cycle: its start `stamp` (monotonic s), `compute` time (s), and whether it
        missed its deadline."""
        i = self._n % self._compute.size
        self._compute[i] = compute
        self._stamp[i] = stamp
        self._n += 1
        if overrun:
            self.overruns += 1
            sec = int(stamp)
            j = sec % RECENT_S
            if self._second[j] != sec:
                self._second[j], self._count[j] = sec, 0
            self._count[j] += 1

    def error(self, message: str) -> None:
        self.errors += 1
        self.last_error = message

    @property
    def cycles(self) -> int:
        return self._n

    def snapshot(self) -> dict[str, Any]:
        """`cycle_hz`, `compute_ms` (median, p99, max over the window), overruns (the
        session's total, and per minute over the last `RECENT_S` s of wall time, or since
        the start when shorter), cycles, errors."""
        n = min(self._n, self._compute.size)
        compute = self._compute[:n].copy()
        stamps = np.sort(self._stamp[:n])
        hz = (n - 1) / (stamps[-1] - stamps[0]) if n > 1 and stamps[-1] > stamps[0] else 0.0
        now = time.monotonic()
        recent = self._second > int(now) - RECENT_S  # the last RECENT_S whole seconds
        span = min(max(now - self._started, 1e-9), float(RECENT_S))
        if n:
            med, p99, mx = np.percentile(compute, [50, 99, 100]) * 1e3
        else:
            med = p99 = mx = 0.0
        return {
            "cycle_hz": float(hz),
            "compute_ms": {"median": float(med), "p99": float(p99), "max": float(mx)},
            "overruns": self.overruns,
            "overruns_per_min": float(self._count[recent].sum()) * 60.0 / span,
            "cycles": self._n,
            "window": n,
            "errors": self.errors,
            "last_error": self.last_error,
        }


class GcPauses:
    """The cyclic garbage collector's pauses, from `gc.callbacks` while installed.

    A collection holds the GIL, so it stalls the loop whichever thread set it off (an API
    request's allocations can). `snapshot`: collections since `install`, the longest pause
    of the last `RECENT_S` s (ms), and how many objects `gc.freeze` keeps out of its reach
    (`freeze_startup_heap`)."""

    def __init__(self) -> None:
        # Collections never overlap (each holds the GIL): one start time.
        self._began: float | None = None
        self._recent: deque[tuple[float, float]] = deque(maxlen=4096)  # (end, pause s)
        self.collections = 0
        self._lock = threading.Lock()

    def _callback(self, phase: str, info: dict[str, Any]) -> None:
        now = time.monotonic()
        if phase == "start":
            self._began = now
            return
        began, self._began = self._began, None
        if began is not None:
            with self._lock:
                self.collections += 1
                self._recent.append((now, now - began))

    def install(self) -> None:
        if self._callback not in gc.callbacks:
            gc.callbacks.append(self._callback)

    def uninstall(self) -> None:
        if self._callback in gc.callbacks:
            gc.callbacks.remove(self._callback)

    def snapshot(self) -> dict[str, Any]:
        since = time.monotonic() - RECENT_S
        with self._lock:
            pauses = [d for end, d in self._recent if end >= since]
            n = self.collections
        return {
            "collections": n,
            "pause_ms_max": 1e3 * max(pauses, default=0.0),
            "frozen": _frozen_count,
        }


def freeze_startup_heap() -> int:
    """Collect once, then move every surviving object out of the collector's reach
    (`gc.freeze`): the modules, the compiled kernel's numba types, the models, the 3D
    scene. For a process that lives as long as its monitor (`jointguard serve`), not for
    one that starts and closes sessions (frozen garbage is never collected). Returns how
    many objects were frozen.

    Why: a full collection of the start-up heap (about 170 000 objects) took 90-125 ms
    here, holding the GIL, a stall of 12 cycles at 125 Hz and 100 at 1 kHz that any
    thread's allocations could set off; after the freeze a full one took 3 µs."""
    global _frozen_count
    gc.collect()
    gc.freeze()
    # Counted once: `gc.get_freeze_count` walks the whole frozen list (1-2 ms with the GIL
    # held for 170 000 objects); called per health snapshot, it slowed the 3D view's loop
    # from 125 to 60 Hz.
    _frozen_count = gc.get_freeze_count()
    return _frozen_count
