"""The batch detector: whole `(T, n)` arrays at once, identical to streaming `step`."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from . import _kernel
from .command import grace_cycles, grace_series
from .config import DetectorConfig
from .core import as_joint_ids, check_sample
from .identify import identify
from .output import Series, empty_arrays
from .residual import (
    check_terms,
    check_threshold,
    fuse_modes,
    recent_peak,
    residual_flags,
    residual_limit,
    residual_series,
    servo_settings,
)
from .segments import cores, run_segments
from .sliding import sliding_local_stats
from .window import finish, window_stats

__all__ = ["detect"]

#: Rows (cycle × joint windows) evaluated at once: bounds the memory of the
#: Hampel filter's local windows (rows · window · hampel_window floats).
_CHUNK_ROWS = 16384


def detect(
    q: object,
    qd: object,
    tau: object,
    q_des: object,
    cfg: DetectorConfig | None = None,
    joint_ids: Sequence[int] | np.ndarray | None = None,
    *,
    momentum: object = None,
    beta: object = None,
    workers: int | None = None,
) -> Series:
    """Run the detector over a whole recording; each input `(T, n)`.

    Gives exactly what `Detector.step` gives when fed the rows one at a time.
    `momentum`, `beta` `(T, n)`: as in `Detector.step` (residual modes only;
    `sim.dynamics.offline_terms` computes them from recorded joint states).
    `workers`: threads of the compiled kernel (default: one per available CPU; the
    numpy path uses one); the result does not depend on it.
    """
    cfg = cfg if cfg is not None else DetectorConfig()
    if not isinstance(cfg, DetectorConfig):
        raise ValueError(f"cfg must be a DetectorConfig, got {type(cfg).__name__}")
    first = np.asarray(q)
    if first.ndim != 2:
        raise ValueError(f"q must have shape (T, n), got {first.shape}")
    shape = first.shape
    sig = [
        check_sample("q", q, shape),
        check_sample("qd", qd, shape),
        check_sample("tau", tau, shape),
        check_sample("q_des", q_des, shape),
    ]
    n_cycles, n = shape
    ids = as_joint_ids(joint_ids, n)
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 256
    ):
        raise ValueError(f"workers must be an integer 1..256, got {workers!r}")
    if _kernel.active() is not None and n > 0:
        return _detect_kernel(sig, cfg, ids, momentum, beta, workers)
    x = np.stack(sig)
    m = cfg.window
    out = empty_arrays(shape)
    out["fault"] = ~np.isfinite(x).all(axis=0)
    ready = np.arange(n_cycles) >= m
    grace = grace_series(x[3], cfg) if cfg.grace > 0 else None  # conditions and residual
    own = None if grace is None else grace[0]
    resid = _residual(sig, cfg, momentum, beta, own) if cfg.uses_residual else None
    if resid is not None:
        out["residual"], out["residual_flag"], rfault, out["residual_limit"] = resid
        out["fault"] |= rfault
    if n_cycles <= m:
        return Series(ready=ready, joint_ids=ids, **out)

    # Window j holds samples j..j+m-1 and serves the cycle k = j + m.
    windows = sliding_window_view(x, m, axis=1)[:, : n_cycles - m]  # (4, T-m, n, m)
    cycles = np.arange(m, n_cycles)
    if cfg.update == "sliding":
        source = cycles - m
    else:
        source = (cycles // m) * m - m  # the window computed at the block's start
    recompute = np.unique(source)
    per_chunk = max(1, _CHUNK_ROWS // n)
    for start in range(0, len(recompute), per_chunk):
        js = recompute[start : start + per_chunk]
        win = windows[:, js].reshape(4, len(js) * n, m)
        span = x[:, js[0] : js[-1] + m]
        if cfg.update == "sliding" and np.isfinite(span).all():
            # Consecutive windows share their samples' centred Hampel statistics.
            med, mad = sliding_local_stats(span[2], m, cfg.hampel_window)
            med, mad = med.reshape(len(js) * n, m), mad.reshape(len(js) * n, m)
            st = finish(win[0], win[1], win[2], win[3], med, mad, cfg)
        else:
            finite = np.isfinite(win).all(axis=0)
            st = window_stats(win[0], win[1], win[2], win[3], cfg, finite)
        # Cycles served by these windows.
        sel = np.flatnonzero((source >= js[0]) & (source <= js[-1]))
        pos = np.searchsorted(js, source[sel])
        ks = cycles[sel]
        raw = st.raw.reshape(len(js), n, 3)[pos]
        st_ready = st.ready.reshape(len(js), n)[pos]
        fmed = st.filtered_median.reshape(len(js), n)[pos]
        g = None if grace is None else (grace[0][ks], grace[1][ks])
        res = identify(x[:, ks], x[:, ks - 1], raw, st_ready, fmed, cfg, g)
        for key, value in res.items():
            out[key][ks] = value
        out["outliers"][ks] = np.where(st_ready, st.outliers.reshape(len(js), n)[pos], 0)
        out["ranges"][ks] = np.where(
            st_ready[..., None], st.ranges.reshape(len(js), n, 3)[pos], 0.0
        )
        out["filtered_torque"][ks] = np.where(
            st_ready, st.filtered_last.reshape(len(js), n)[pos], 0.0
        )
        out["joint_ready"][ks] = st_ready
    if resid is not None:
        out["fault"] |= resid[2]  # identify rewrote ready rows
        fused = fuse_modes(out["collision"][m:], out["residual_flag"][m:], cfg.mode)
        out["collision"][m:] = fused & ~out["fault"][m:]
    return Series(ready=ready, joint_ids=ids, **out)


def _residual(
    sig: list[np.ndarray],
    cfg: DetectorConfig,
    momentum: object,
    beta: object,
    own: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The momentum residual over a whole run: `(r, flag, fault, limit)`, `(T, n)` each, from
    `sig` = [q, qd, tau, q_des] and the model terms (checked first: bad terms are refused
    before any other work); `own`: `grace_series`'s mask if the caller has it."""
    shape = sig[0].shape
    thr = check_threshold(cfg.residual_threshold, shape[1])
    if thr is None:  # never: a residual mode's config requires the threshold
        raise RuntimeError("residual mode without a residual_threshold")
    mom = check_terms("momentum", momentum, shape, cfg.mode)
    bet = check_terms("beta", beta, shape, cfg.mode)
    q, qd, tau, q_des = sig
    gate, kp, kv, limit = servo_settings(cfg, shape[1])
    r, valid = residual_series(
        tau, mom, bet, cfg.residual_gain, cfg.residual_median, cfg.dt, gate, kp, kv, limit,
        q=q, qd=qd, q_des=q_des, torque=cfg.residual_torque,
    )  # fmt: skip
    static = cfg.residual_margin * thr
    cycles = cfg.adaptive_cycles
    impl = _kernel.active()
    if impl is not None:  # one compiled pass: the same values as below
        rows = np.zeros(shape[0], dtype=bool)
        if cycles and cfg.grace > 0:
            impl.grace_rows(
                np.ascontiguousarray(q_des), cfg.dt, cfg.grace_jerk, grace_cycles(cfg),
                cfg.grace_trigger == "jerk+start", rows,
            )  # fmt: skip
        limit, flag = np.empty(shape), np.empty(shape, dtype=bool)
        impl.limit_run(
            r, valid, static, cycles, cfg.adaptive_guard_cycles, cfg.residual_adaptive,
            cfg.residual_adaptive_floor, rows, limit, flag,
        )  # fmt: skip
        return r, flag, ~(np.isfinite(mom) & np.isfinite(bet)), limit
    if cycles:
        if own is None and cfg.grace > 0:
            own = grace_series(q_des, cfg)[0]
        grace = None if own is None else np.asarray(own.any(axis=1))
        c, floor = cfg.residual_adaptive, cfg.residual_adaptive_floor
        peak = recent_peak(r, cycles, cfg.adaptive_guard_cycles)
        limit = residual_limit(static, peak, grace, c, floor)
    else:
        limit = static
    flag = residual_flags(r, valid, limit)
    limit = np.broadcast_to(limit, shape).copy()
    return r, flag, ~(np.isfinite(mom) & np.isfinite(bet)), limit


def _detect_kernel(
    sig: list[np.ndarray],
    cfg: DetectorConfig,
    ids: np.ndarray,
    momentum: object,
    beta: object,
    workers: int | None,
) -> Series:
    """`detect` through the compiled kernel: a fresh stream over the whole run (so it is
    `step` by construction), the residual from `residual_series` as on the numpy path.
    Working memory beyond inputs and outputs: per thread, the stream's state and one
    chunk's copy where a signal is not C-contiguous float64 (`detector.segments`)."""
    shape = sig[0].shape
    n_cycles = shape[0]
    m = cfg.window
    res = _residual(sig, cfg, momentum, beta) if cfg.uses_residual else None
    out = _kernel.unpack(run_segments(sig, cfg, ids, cores() if workers is None else workers))
    if res is None:
        out["residual"], out["residual_flag"] = np.zeros(shape), np.zeros(shape, dtype=bool)
        out["residual_limit"] = np.zeros(shape)
    else:
        out["residual"], out["residual_flag"], rfault, out["residual_limit"] = res
        out["fault"] = out["fault"] | rfault
        fused = fuse_modes(out["collision"][m:], out["residual_flag"][m:], cfg.mode)
        out["collision"][m:] = fused & ~out["fault"][m:]
    return Series(ready=np.arange(n_cycles) >= m, joint_ids=ids, **out)
