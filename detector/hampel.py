"""Moving Hampel filter (paper Eq. 1-2, spec §2.1), vectorised over rows.

The local window of sample `i` is `max(0, i-h) .. min(m-1, i+h)` with
`h = (window-1)/2`: it shrinks at the ends instead of being padded. NaN
entries count as missing: they belong to no local window, are never outliers
and stay NaN in the output.
"""

from __future__ import annotations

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
    n, m = x.shape
    good = ~bad & ~np.isnan(x)
    idx = np.broadcast_to(np.arange(m), (n, m))
    prev = np.maximum.accumulate(np.where(good, idx, -1), axis=1)
    nxt = np.minimum.accumulate(np.where(good, idx, m)[:, ::-1], axis=1)[:, ::-1]
    has_prev, has_next = prev >= 0, nxt < m
    rows = np.arange(n)[:, None]
    xp = x[rows, np.clip(prev, 0, m - 1)]
    xn = x[rows, np.clip(nxt, 0, m - 1)]
    span = np.where(has_prev & has_next & (nxt > prev), nxt - prev, 1)
    slope = (xn - xp) / span
    interp = slope * (idx - prev) + xp
    value = np.where(
        has_prev & has_next, interp, np.where(has_prev, xp, np.where(has_next, xn, med))
    )
    return np.where(bad, value, x)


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


def _hampel_rows(
    x: np.ndarray, window: int, n_sigmas: float, fill: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The filter on a (N, m) float array whose missing entries are NaN."""
    h = (window - 1) // 2
    local = _local_windows(x, h)
    med = _sorted_median(local)
    mad = MAD_SCALE * _sorted_median(np.abs(local - med[..., None]))
    dev = x - med
    with np.errstate(invalid="ignore"):
        outliers = np.abs(dev) > n_sigmas * mad
    if fill == "linear":
        filtered = _linear_fill(x, outliers, med)
    else:
        filtered = np.where(outliers, med + np.sign(dev) * (n_sigmas * mad), x)
    return filtered, outliers, med, mad
