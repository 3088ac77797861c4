"""Moving Hampel filter (paper Eq. 1-2, spec §2.1), vectorised over rows.

The local window of sample `i` is `max(0, i-h) .. min(m-1, i+h)` with
`h = (window-1)/2`: it shrinks at the ends instead of being padded. NaN
entries count as missing: they belong to no local window, are never outliers
and stay NaN in the output.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

__all__ = ["MAD_SCALE", "HampelResult", "hampel_filter"]

#: C = -1 / (sqrt(2) * erfcinv(3/2)): makes the MAD a consistent estimate of σ.
MAD_SCALE = 1.4826022185056018


@dataclass(frozen=True)
class HampelResult:
    """Output of `hampel_filter`, every array with the input's shape."""

    filtered: np.ndarray  # outliers replaced
    outliers: np.ndarray  # bool
    median: np.ndarray  # local median med_i
    mad: np.ndarray  # scaled local MAD, C · median(|local - med_i|)


def _sorted_median(windows: np.ndarray) -> np.ndarray:
    """Median over the last axis of `windows`, NaN = missing; (..., Ws) -> (...).

    Even counts give the mean of the two middle values. np.sort puts NaN last,
    so the middle of the first `count` entries is found by index.
    """
    s = np.sort(windows, axis=-1)
    count = windows.shape[-1] - np.isnan(windows).sum(axis=-1)
    lo = np.maximum(count - 1, 0) // 2
    hi = count // 2
    hi = np.minimum(hi, windows.shape[-1] - 1)
    a = np.take_along_axis(s, lo[..., None], axis=-1)[..., 0]
    b = np.take_along_axis(s, hi[..., None], axis=-1)[..., 0]
    return 0.5 * (a + b)


def _local_windows(x: np.ndarray, h: int) -> np.ndarray:
    """(N, m) -> (N, m, 2h+1) views of each sample's neighbourhood, NaN beyond the ends."""
    n, m = x.shape
    padded = np.full((n, m + 2 * h), np.nan)
    padded[:, h : h + m] = x
    return sliding_window_view(padded, 2 * h + 1, axis=1)


def _linear_fill(x: np.ndarray, bad: np.ndarray, med: np.ndarray) -> np.ndarray:
    """Replace `bad` entries of each row by linear interpolation between the
    nearest good (finite, not bad) samples of the row; one side only: that
    sample; none: the local median."""
    m = x.shape[1]
    good = ~bad & ~np.isnan(x)
    idx = np.arange(m)
    prev = np.maximum.accumulate(np.where(good, idx, -1), axis=1)
    nxt = np.minimum.accumulate(np.where(good, idx, m)[:, ::-1], axis=1)[:, ::-1]
    r, c = np.nonzero(bad)  # few: the interpolation runs on these entries only
    a, b = prev[r, c], nxt[r, c]
    has_a, has_b = a >= 0, b < m
    xa, xb = x[r, np.maximum(a, 0)], x[r, np.minimum(b, m - 1)]
    both = has_a & has_b
    slope = (xb - xa) / np.where(both, b - a, 1)
    value = np.where(
        both, slope * (c - a) + xa, np.where(has_a, xa, np.where(has_b, xb, med[r, c]))
    )
    out = x.copy()
    out[r, c] = value
    return out


def hampel_filter(
    x: np.ndarray,
    window: int = 9,
    n_sigmas: float = 3.0,
    fill: Literal["linear", "clip"] = "linear",
    axis: int = -1,
) -> HampelResult:
    """Moving Hampel filter along `axis` of `x` (any shape).

    Sample `i` is an outlier iff `|x_i - med_i| > n_sigmas · mad_i` (strict; with
    `mad_i = 0` any deviation is one). Outliers are replaced per `fill`:
    "linear" interpolates between the nearest non-outliers, "clip" puts them at
    `med_i ± n_sigmas · mad_i`.
    """
    if window < 1 or window % 2 == 0:
        raise ValueError(f"window must be a positive odd number, got {window}")
    if fill not in ("linear", "clip"):
        raise ValueError(f"fill must be 'linear' or 'clip', got {fill!r}")
    arr = np.asarray(x, dtype=np.float64)
    moved = np.moveaxis(arr, axis, -1)
    flat = np.ascontiguousarray(moved).reshape(-1, moved.shape[-1])
    flat = np.where(np.isfinite(flat), flat, np.nan)
    filtered, outliers, med, mad = _hampel_rows(flat, window, n_sigmas, fill)

    def back(a: np.ndarray) -> np.ndarray:
        return np.moveaxis(a.reshape(moved.shape), -1, axis)

    return HampelResult(back(filtered), back(outliers), back(med), back(mad))


@functools.cache
def _gather(m: int, ws: int) -> np.ndarray:
    """(m, ws) column indices of each sample's neighbourhood in a row padded by h each side.

    A gather is cheaper than `sliding_window_view` for the small rows of one cycle."""
    return np.arange(m)[:, None] + np.arange(ws)


@functools.cache
def _median_index(m: int, ws: int) -> tuple[np.ndarray, np.ndarray]:
    """Flat indices, into `(m, ws)` rows of sorted local windows, of the two middle
    values of each (truncated) local window of a full row of `m` samples."""
    h = (ws - 1) // 2
    i = np.arange(m)
    count = np.minimum(m - 1, i + h) - np.maximum(0, i - h) + 1
    return i * ws + (count - 1) // 2, i * ws + count // 2


def _local_stats(x: np.ndarray, window: int, finite: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Local median and scaled MAD `(N, m)` of a (N, m) array (NaN = missing).

    `finite=True` promises there is no NaN: each local window's size is then
    known in advance, which saves counting (same results, bit for bit).
    """
    h = (window - 1) // 2
    if not finite:
        local = _local_windows(x, h)
        med = _sorted_median(local)
        return med, MAD_SCALE * _sorted_median(np.abs(local - med[..., None]))
    n, m = x.shape
    padded = np.full((n, m + 2 * h), np.inf)
    padded[:, h : h + m] = x
    local = padded[:, _gather(m, window)]
    lo, hi = _median_index(m, window)
    s = np.sort(local, axis=-1).reshape(n, m * window)
    med = 0.5 * (s[:, lo] + s[:, hi])
    s = np.sort(np.abs(local - med[..., None]), axis=-1).reshape(n, m * window)
    return med, MAD_SCALE * (0.5 * (s[:, lo] + s[:, hi]))


def _replace(
    x: np.ndarray, med: np.ndarray, mad: np.ndarray, n_sigmas: float, fill: str
) -> tuple[np.ndarray, np.ndarray]:
    """Outlier mask and filtered samples from the local statistics."""
    dev = x - med
    outliers = np.abs(dev) > n_sigmas * mad  # NaN (missing) compares False
    if not outliers.any():
        return x, outliers
    if fill == "linear":
        return _linear_fill(x, outliers, med), outliers
    return np.where(outliers, med + np.sign(dev) * (n_sigmas * mad), x), outliers


def _hampel_rows(
    x: np.ndarray, window: int, n_sigmas: float, fill: str, finite: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The filter on a (N, m) float array whose missing entries are NaN."""
    med, mad = _local_stats(x, window, finite)
    filtered, outliers = _replace(x, med, mad, n_sigmas, fill)
    return filtered, outliers, med, mad
