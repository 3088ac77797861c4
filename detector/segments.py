"""The batch kernel run on several cores: the recording cut into consecutive segments,
one thread each (the kernel releases the GIL).

A fresh detector's state at cycle `k` depends only on the samples of the last
`lead(cfg)` cycles: the window of the last `window` samples (the held block results:
the block's start window, at most `2·window` back), the centred Hampel statistics of
its samples (`hampel_window` more), and the commands that the grace looks at (`G + 3`).
So the thread of a segment starting at cycle `s` starts a detector at `s − lead`, as if
nothing came before (`Detector._start_at`), runs the lead-in rows into scratch outputs,
and from `s` on gives exactly what one detector run over the whole recording gives
(tests/test_kernel.py checks it for every option and for non-finite samples).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from . import _kernel
from .config import DetectorConfig

__all__ = ["MIN_SEGMENT", "cores", "lead", "run_segments"]

#: Fewest cycles per segment: below it a thread's lead-in and start-up cost more than
#: the segment saves.
MIN_SEGMENT = 2048


def cores() -> int:
    """The CPUs this process may run on (at least 1): `detect`'s threads, a sweep's
    worker processes."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def lead(cfg: DetectorConfig) -> int:
    """Cycles a segment's detector runs before its first output row: the history that
    any cycle's outputs depend on (see the module docstring), rounded up to whole
    windows."""
    m, h = cfg.window, (cfg.hampel_window - 1) // 2
    g = round(cfg.grace / cfg.dt) if cfg.grace > 0 else 0
    need = 2 * m + 2 * h + g + 4
    return -(-need // m) * m


def run_segments(
    sig: Sequence[np.ndarray],
    cfg: DetectorConfig,
    ids: np.ndarray,
    workers: int,
) -> tuple[np.ndarray, ...]:
    """The kernel's outputs (`_kernel.outputs`) of a fresh stream over `sig` = [q, qd,
    tau, q_des], each `(T, n)`, computed by up to `workers` threads. Working memory
    beyond the outputs: per thread, a detector's state, a chunk's copy of non-contiguous
    signals and `lead(cfg)` rows of scratch outputs."""
    from .core import Detector  # core imports this module's users

    t_len, n = sig[0].shape
    pre = lead(cfg)
    parts = max(1, min(workers, t_len // max(MIN_SEGMENT, pre)))  # each starts >= pre
    bounds = [t_len * i // parts for i in range(parts + 1)]
    # Each thread zeroes its own rows before its kernel run: writing the outputs the
    # first time (the OS zeroing fresh pages) is most of their cost in a block-mode run.
    arrays = _kernel.outputs((t_len, n), zero=False)

    def segment(i: int) -> None:
        a, b = bounds[i], bounds[i + 1]
        _kernel.zero_rows(arrays, a, b)
        det = Detector(cfg, n, ids)
        if a > 0:
            det._start_at(a - pre)
            det._run_chunks([s[a - pre : a] for s in sig], _kernel.outputs((pre, n)))
        det._run_chunks([s[a:b] for s in sig], tuple(arr[a:b] for arr in arrays))

    if parts == 1:
        segment(0)
    else:
        with ThreadPoolExecutor(parts, thread_name_prefix="detect") as pool:
            for done in [pool.submit(segment, i) for i in range(parts)]:
                done.result()  # re-raises a thread's error here
    return arrays
