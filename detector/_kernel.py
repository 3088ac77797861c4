"""Which implementation of the conditions runs: the compiled kernel or the numpy path.

`JOINTGUARD_KERNEL` (read once, at import of `detector`):
  "auto" (default): the numba kernel if numba imports, else numpy;
  "numba": the kernel, or an ImportError naming the missing package;
  "numpy": the pure-numpy path (the reference; numba is never imported).
Both give the same results (tests/test_kernel.py). numba is an optional dependency
(`pip install jointguard[fast]`). The kernel compiles on first use (`warm`, called by
`Detector()` and `detect`), or loads from numba's on-disk cache.
"""

from __future__ import annotations

import functools
import importlib
import math
import os
import time
from types import ModuleType
from typing import Literal, get_args

import numpy as np

from .config import DetectorConfig

__all__ = [
    "FIELDS",
    "KERNELS",
    "NO_RUN",
    "Kernel",
    "active",
    "load_kernel",
    "name",
    "outputs",
    "params",
    "unpack",
    "use",
    "warm",
    "zero_rows",
]

Kernel = Literal["auto", "numba", "numpy"]
KERNELS: tuple[str, ...] = get_args(Kernel)
ENV = "JOINTGUARD_KERNEL"
#: A joint's `estart` (kernel state) when its last sliding cycle did not take the cached
#: path (`_kernel_impl._window`). Defined before the kernel module is imported, which
#: reads it from here.
NO_RUN = 1 << 62

_impl: ModuleType | None = None
_warm_s: float | None = None


def load_kernel(choice: str, module: str) -> ModuleType | None:
    """The compiled module `module` (an absolute name, e.g. "detector._kernel_impl") for a
    `JOINTGUARD_KERNEL` value `choice`, or None for the numpy path: "auto" imports it if
    numba is there, "numba" must (an ImportError naming the missing package), "numpy"
    never imports it. The simulator's kernel (`sim._kernel`) takes the same switch."""
    if choice not in KERNELS:
        raise ValueError(f"{ENV} must be one of {KERNELS}, got {choice!r}")
    if choice == "numpy":
        return None
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        if choice == "numba":
            raise ImportError(
                f"{ENV}=numba but numba cannot be imported ({exc}); "
                "install it with `pip install jointguard[fast]` or set "
                f"{ENV}=numpy"
            ) from exc
        return None


def _load(choice: str) -> ModuleType | None:
    return load_kernel(choice, f"{__package__}._kernel_impl")


_impl = _load(os.environ.get(ENV, "auto").strip().lower() or "auto")


def active() -> ModuleType | None:
    """The kernel module in use, or None for the numpy path."""
    return _impl


def name() -> str:
    """'numba' or 'numpy': the implementation in use."""
    return "numpy" if _impl is None else "numba"


def use(choice: Kernel) -> None:
    """Switch implementation at run time (tests, benchmarks): "numba", "numpy" or "auto".
    Detectors constructed before keep theirs."""
    global _impl
    _impl = _load(choice)


def params(cfg: DetectorConfig) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's `prm` (float64) and `iprm` (int64) vectors for `cfg`."""
    prm = np.array([cfg.dt, cfg.n_sigmas, *cfg.scale, *cfg.floor, cfg.grace_jerk, cfg.grace_scale])
    need = {"all": 3, "majority": 2, "any": 1}[cfg.fusion]
    g = round(cfg.grace / cfg.dt) if cfg.grace > 0 else 0
    iprm = np.array(
        [
            cfg.window,
            (cfg.hampel_window - 1) // 2,
            cfg.fill == "linear",
            cfg.condition1 == "tracking",
            need,
            g,
            cfg.grace_trigger == "jerk+start",
        ],
        dtype=np.int64,
    )
    return prm, iprm


#: The kernel's output arrays, in `run`'s argument order: `Series` / `StepOutput` fields.
FIELDS = (
    "values",
    "thresholds",
    "ranges",
    "readings",
    "excess_torque",
    "displacement",
    "velocity_change",
    "filtered_torque",
    "conditions",
    "collision",
    "fault",
    "joint_ready",
    "outliers",
)
_TRIPLES = ("values", "thresholds", "ranges", "readings", "conditions")
_BOOLS = ("conditions", "collision", "fault", "joint_ready")


def outputs(shape: tuple[int, ...], zero: bool = True) -> tuple[np.ndarray, ...]:
    """Zeroed output arrays of `run` (order `FIELDS`) for `shape` = (T, n): each field
    contiguous, (T, n, 3) or (T, n); bool, int64 (outliers) or float64.

    All of them are views of one buffer: a large one gets transparent huge pages (numpy
    asks for them from 4 MB on), whose first touch costs far less than that of 4 KiB
    pages (a batch's outputs are about 150 bytes per joint-sample; their first touch was
    a third of a block-mode `detect`). So a field kept alone keeps the whole buffer.
    `zero=False`: left as allocated; the caller zeroes every row before the kernel
    writes it (`zero_rows`: `detect`'s threads, each its own rows, in order, so that the
    pages are faulted in before the kernel's interleaved first writes to 13 fields, which
    fault far more slowly). Zeroed (`np.zeros`): a step's row, in half the time."""
    size, layout = _layout(tuple(shape))
    buf = np.zeros(size, dtype=np.uint8) if zero else np.empty(size, dtype=np.uint8)
    return tuple([np.ndarray(dims, dtype, buf, offset) for dims, dtype, offset in layout])


def zero_rows(arrays: tuple[np.ndarray, ...], a: int, b: int) -> None:
    """Zero rows `a:b` of every `outputs` array, field after field (each a contiguous
    run of memory). Threads may zero their own rows at once: the cost is mostly the
    OS's zeroing of fresh pages at their first touch, which two threads share (0.57×
    one thread's time)."""
    for arr in arrays:
        arr[a:b] = 0


@functools.lru_cache(maxsize=8)
def _layout(
    shape: tuple[int, ...],
) -> tuple[int, tuple[tuple[tuple[int, ...], np.dtype, int], ...]]:
    """Bytes of `outputs`' buffer and each field's (shape, dtype, byte offset)."""
    layout = []
    size = 0
    for f in FIELDS:
        dtype = np.dtype(bool if f in _BOOLS else np.int64 if f == "outliers" else np.float64)
        dims = (*shape, 3) if f in _TRIPLES else shape
        layout.append((dims, dtype, size))
        size += -(-math.prod(dims) * dtype.itemsize // 64) * 64  # own cache lines
    return max(size, 1), tuple(layout)


def unpack(arrays: tuple[np.ndarray, ...], row: int | None = None) -> dict[str, np.ndarray]:
    """`{field: array}` from `outputs` arrays (views, no copies); `row`: that cycle only."""
    if row is not None:
        arrays = tuple(a[row] for a in arrays)
    return dict(zip(FIELDS, arrays, strict=True))


def warm() -> float | None:
    """Compile (or load from cache) the kernel once per process; seconds it took the first
    time, None on the numpy path."""
    global _warm_s
    impl = _impl
    if impl is None:
        return None
    if _warm_s is None:
        t0 = time.perf_counter()
        for update in ("block", "sliding"):
            cfg = DetectorConfig(window=3, hampel_window=3, update=update)
            prm, iprm = params(cfg)
            n, t_len = 1, 5
            x = tuple(np.zeros((t_len, n)) for _ in range(4))
            hist = np.full((4, n, 4 * cfg.window), np.nan)
            stf, sti = np.zeros((n, 8)), np.zeros((n, 2), dtype=np.int64)
            cmed, cmad = np.zeros((n, 4 * cfg.window)), np.zeros((n, 4 * cfg.window))
            sliding = update == "sliding"
            impl.run(
                hist, -1, 0, True, x, prm, iprm, sliding, stf, sti, cmed, cmad, 0, np.full(n, -1),
                np.zeros((n, cfg.hampel_window)), np.full(n, -1),
                np.zeros((n, 2 * cfg.window, 1)), np.zeros((n, 2 * cfg.window, 1)),
                np.full(n, NO_RUN), np.zeros((2 * n, 2 * cfg.window)), np.zeros(n, np.int64),
                np.zeros((n, cfg.window + 1, 6)), *outputs((t_len, n)),
            )  # fmt: skip
        # The residual in batch (`residual.residual_series`, `batch._residual`).
        z, zb = np.zeros((5, 1)), np.zeros((5, 1), dtype=bool)
        impl.residual_run(z, z, z, z, z, z, np.zeros((4, 1)), 0, 2, 3, 0.5, 0.008, z.copy(), zb)
        rows = np.zeros(5, dtype=bool)
        impl.grace_rows(z, 0.008, 1.0, 2, True, rows)
        impl.limit_run(z, zb, np.ones(1), 2, 1, 3.0, 0.1, rows, z.copy(), zb.copy())
        # The streaming residual's step (`residual.ResidualObserver`, `RecentPeak`).
        v, b = np.zeros(1), np.zeros(1, dtype=bool)
        impl.observer_step(
            np.zeros((4, 1)), v, v, np.zeros((4, 1)), 0, 2, np.zeros((3, 1, 1)), np.zeros(1),
            np.zeros(1, dtype=np.int64), np.zeros((3, 1)), 1, 0.5, 0.008, np.empty(1), b,
        )  # fmt: skip
        static = np.ones(1)
        static.setflags(write=False)
        impl.limit_step(np.zeros((2, 1)), 0, True, 1, v, b, static, 3.0, 0.1, True, v.copy(), b)
        impl.grace_any(np.zeros((4, 1, 4)), 0, v, np.zeros(1, dtype=np.int64), 0, prm, iprm)
        _warm_s = time.perf_counter() - t0
    return _warm_s
