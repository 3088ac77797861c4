"""The Evaluation layer: requirements of the three conditions over a window (spec §2).

Everything here works on rows: `(N, m)` arrays, one row per (cycle, joint)
window, so the streaming detector (N = joints) and the batch one
(N = cycles × joints) share one implementation and agree bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import DetectorConfig
from .hampel import _local_stats, _replace, _sorted_median

__all__ = ["WindowStats", "window_stats"]

#: A joint needs this many finite samples in its window to be evaluated (spec §6).
MIN_FINITE = 3


@dataclass(frozen=True)
class WindowStats:
    """Per-row results over one window; shapes `(N,)` or `(N, 3)`."""

    raw: np.ndarray  # (N, 3) T1 (MAM, or max |Δ(Pc−Pd)|), T2 (dP_max), T3 (S_max), unscaled
    outliers: np.ndarray  # (N,) int, torque samples the filter replaced
    ranges: np.ndarray  # (N, 3) max - min of position, velocity, filtered torque
    filtered_median: np.ndarray  # (N,) median of the filtered torque
    filtered_last: np.ndarray  # (N,) newest filtered torque sample
    ready: np.ndarray  # (N,) bool, at least MIN_FINITE finite samples
    hampel_median: np.ndarray  # (N, m) local medians of the torque (compacted order)
    hampel_mad: np.ndarray  # (N, m) local scaled MADs

    def take(self, rows: np.ndarray | slice) -> WindowStats:
        return WindowStats(*(getattr(self, f)[rows] for f in self.__dataclass_fields__))


def _compact(valid: np.ndarray, *signals: np.ndarray) -> list[np.ndarray]:
    """Move each row's valid samples to the front (order kept), NaN after them."""
    order = np.argsort(~valid, axis=1, kind="stable")
    keep = np.take_along_axis(valid, order, axis=1)
    return [np.where(keep, np.take_along_axis(s, order, axis=1), np.nan) for s in signals]


def _max_abs_diff(x: np.ndarray) -> np.ndarray:
    d = np.abs(np.diff(x, axis=1))
    if np.isnan(d).any():
        d = np.where(np.isnan(d), -np.inf, d)
    return d.max(axis=1)


def _span(x: np.ndarray) -> np.ndarray:
    if np.isnan(x).any():
        return np.nanmax(x, axis=1) - np.nanmin(x, axis=1)
    return x.max(axis=1) - x.min(axis=1)


def window_stats(
    pos: np.ndarray,
    vel: np.ndarray,
    tau: np.ndarray,
    des: np.ndarray,
    cfg: DetectorConfig,
    valid: np.ndarray | None = None,
) -> WindowStats:
    """Requirements over windows of `m` samples, oldest first; all inputs `(N, m)`.

    `valid` marks samples whose four signals are finite; invalid samples take
    no part (the row is computed from its valid samples, in order).
    """
    all_valid = valid is None or bool(valid.all())
    if valid is not None and not all_valid:
        ready_rows = valid.sum(axis=1) >= MIN_FINITE
        pos, vel, tau, des = _compact(valid, pos, vel, tau, des)
        # A row with too few samples is not evaluated; zeros keep the reductions
        # below free of all-NaN rows (their results are masked by `ready`).
        blank = ~ready_rows[:, None]
        pos, vel, tau, des = (np.where(blank, 0.0, s) for s in (pos, vel, tau, des))
    else:
        ready_rows = np.ones(pos.shape[0], dtype=bool)

    med, mad = _local_stats(tau, cfg.hampel_window, finite=all_valid)
    return finish(pos, vel, tau, des, med, mad, cfg, all_valid, ready_rows)


def finish(
    pos: np.ndarray,
    vel: np.ndarray,
    tau: np.ndarray,
    des: np.ndarray,
    med: np.ndarray,
    mad: np.ndarray,
    cfg: DetectorConfig,
    all_valid: bool = True,
    ready_rows: np.ndarray | None = None,
) -> WindowStats:
    """The rest of `window_stats`, given the Hampel filter's local median and MAD."""
    if ready_rows is None:
        ready_rows = np.ones(pos.shape[0], dtype=bool)
    filtered, outl = _replace(tau, med, mad, cfg.n_sigmas, cfg.fill)
    if all_valid:  # no NaN to step around: fewer, larger numpy calls
        raw = np.empty((pos.shape[0], 3))
        err = pos - des
        c1 = err if cfg.condition1 == "tracking" else pos
        raw[:, 0] = np.abs(c1[:, 1:] - c1[:, :-1]).max(axis=1)
        raw[:, 1] = np.abs(err).max(axis=1)
        raw[:, 2] = np.abs(filtered[:, 1:] - filtered[:, :-1]).max(axis=1) / cfg.dt
        ranges = np.empty((pos.shape[0], 3))
        for j, x in enumerate((pos, vel, filtered)):  # three signals, not joints
            ranges[:, j] = x.max(axis=1) - x.min(axis=1)
        return WindowStats(
            raw,
            outl.sum(axis=1),
            ranges,
            _median_rows(filtered),
            filtered[:, -1],
            ready_rows,
            med,
            mad,
        )
    raw = np.empty((pos.shape[0], 3))
    raw[:, 0] = _max_abs_diff(pos - des if cfg.condition1 == "tracking" else pos)
    raw[:, 1] = _max_abs_diff_pair(pos, des)
    raw[:, 2] = _max_abs_diff(filtered) / cfg.dt
    ranges = np.stack([_span(pos), _span(vel), _span(filtered)], axis=1)
    fmed = _sorted_median(filtered)
    count = (~np.isnan(filtered)).sum(axis=1)
    last = np.take_along_axis(filtered, np.maximum(count - 1, 0)[:, None], axis=1)[:, 0]
    return WindowStats(raw, outl.sum(axis=1), ranges, fmed, last, ready_rows, med, mad)


def _max_abs_diff_pair(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = np.abs(a - b)
    if np.isnan(d).any():
        d = np.where(np.isnan(d), -np.inf, d)
    return d.max(axis=1)


def _median_rows(x: np.ndarray) -> np.ndarray:
    m = x.shape[1]
    s = np.sort(x, axis=1)
    return 0.5 * (s[:, (m - 1) // 2] + s[:, m // 2])
