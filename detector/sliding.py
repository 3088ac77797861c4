"""Incremental Hampel statistics for the sliding window.

When the window slides by one sample, every position whose local window lies
wholly inside it (`h <= i <= m-1-h`) keeps the centred median and MAD it had
before: they depend on that sample's neighbourhood only. Only the `h`
truncated windows at each end and one newly completed centred window change.
So a cycle sorts `2h+1` local windows instead of `m`, and the results are
bit-identical to recomputing everything (`hampel._local_stats`).

The cache shares the detector's ring layout: the sample at ring column `c`
has its centred statistics at column `c` (and `c + cap`, the ring being
stored twice over so that any run of samples is one slice).
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from .hampel import MAD_SCALE


class SlidingHampel:
    """Centred local statistics of past samples, for windows free of NaN."""

    def __init__(self, n: int, window: int, hampel_window: int, cap: int) -> None:
        h = (hampel_window - 1) // 2
        self._n, self._m, self._ws, self._h, self._cap = n, window, hampel_window, h, cap
        self._med = np.zeros((n, 2 * cap))
        self._mad = np.zeros((n, 2 * cap))
        self._pad = np.full((n, h), np.inf)
        # Local windows needed: positions 0..h-1 (left end), then m-1-h..m-1
        # (the newly completed centred one and the right end), taken from
        # [inf*h, W[:2h], W[m-1-2h:], inf*h] at these start offsets.
        self._gather = np.r_[0:h, 3 * h : 4 * h + 1][:, None] + np.arange(hampel_window)
        counts = np.r_[h + 1 : 2 * h + 1, 2 * h + 1 : h : -1]
        base = np.arange(2 * h + 1) * hampel_window
        self._lo = base + (counts - 1) // 2
        self._hi = base + counts // 2
        self._first = self._last = -1  # absolute indices of cached samples; -1: empty

    def invalidate(self) -> None:
        self._first = self._last = -1

    def usable(self, k: int) -> bool:
        """Whether the interior of the window of cycle `k` is cached."""
        m, h = self._m, self._h
        return self._first >= 0 and self._first <= k - m + h and self._last >= k - 2 - h

    def prime(self, med: np.ndarray, mad: np.ndarray, newest: int, k: int) -> None:
        """Store the interior of fully computed `(n, m)` statistics of cycle `k`'s window.

        `newest` is the ring column of sample `k-1`.
        """
        m, h, cap = self._m, self._h, self._cap
        cols = np.arange(newest + cap - m + 1 + h, newest + cap - h + 1) % cap
        for buf, src in ((self._med, med), (self._mad, mad)):
            buf[:, cols] = src[:, h : m - h]
            buf[:, cols + cap] = src[:, h : m - h]
        self._first, self._last = k - m + h, k - 1 - h

    def compute(self, tau: np.ndarray, newest: int, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Local median and MAD `(n, m)` of the window `tau` `(n, m)` of cycle `k`."""
        m, h, cap = self._m, self._h, self._cap
        both = np.concatenate([self._pad, tau[:, : 2 * h], tau[:, m - 1 - 2 * h :], self._pad], 1)
        local = both[:, self._gather]
        s = np.sort(local, axis=-1).reshape(self._n, -1)
        med_e = 0.5 * (s[:, self._lo] + s[:, self._hi])
        s = np.sort(np.abs(local - med_e[..., None]), axis=-1).reshape(self._n, -1)
        mad_e = MAD_SCALE * (0.5 * (s[:, self._lo] + s[:, self._hi]))
        centre = (newest - h) % cap
        for buf, src in ((self._med, med_e), (self._mad, mad_e)):
            buf[:, centre] = src[:, h]
            buf[:, centre + cap] = src[:, h]
        self._last = k - 1 - h
        a, b = newest + cap - m + 1 + h, newest + cap - h
        med = np.concatenate([med_e[:, :h], self._med[:, a:b], med_e[:, h:]], axis=1)
        mad = np.concatenate([mad_e[:, :h], self._mad[:, a:b], mad_e[:, h:]], axis=1)
        return med, mad


def _edge_stats(edges: np.ndarray, counts: np.ndarray, ws: int) -> tuple[np.ndarray, np.ndarray]:
    """Median and MAD of inf-padded local windows `(..., k, ws)` holding `counts` (k,) values."""
    shape = edges.shape
    base = np.arange(shape[-2]) * ws
    lo, hi = base + (counts - 1) // 2, base + counts // 2
    s = np.sort(edges, axis=-1).reshape(*shape[:-2], -1)
    med = 0.5 * (s[..., lo] + s[..., hi])
    s = np.sort(np.abs(edges - med[..., None]), axis=-1).reshape(*shape[:-2], -1)
    return med, MAD_SCALE * (0.5 * (s[..., lo] + s[..., hi]))


def sliding_local_stats(
    tau: np.ndarray, window: int, hampel_window: int
) -> tuple[np.ndarray, np.ndarray]:
    """Local median and MAD `(J, n, m)` of every window `tau[j : j+m]` of a finite
    series `tau` `(T, n)`, `J = T - m + 1`: the batch form of `SlidingHampel`.

    Each sample's centred statistics are computed once and shared by the
    windows that hold it; only the truncated windows at the ends are per window.
    """
    m, ws, h = window, hampel_window, (hampel_window - 1) // 2
    t_len, n = tau.shape
    n_win = t_len - m + 1
    series = np.moveaxis(tau, 0, 1)  # (n, T)
    centred_med, centred_mad = _edge_stats(
        sliding_window_view(series, ws, axis=1), np.full(t_len - 2 * h, ws), ws
    )  # (n, T-2h): samples h..T-1-h
    inner_med = sliding_window_view(centred_med, m - 2 * h, axis=1)[:, :n_win]
    inner_mad = sliding_window_view(centred_mad, m - 2 * h, axis=1)[:, :n_win]
    if h == 0:
        return np.moveaxis(inner_med, 0, 1), np.moveaxis(inner_mad, 0, 1)
    pad = np.full((n, n_win, h), np.inf)
    heads = sliding_window_view(series, 2 * h, axis=1)  # windows' first / last 2h samples
    left = np.concatenate([pad, heads[:, :n_win]], axis=2)
    right = np.concatenate([heads[:, m - 2 * h : m - 2 * h + n_win], pad], axis=2)
    lmed, lmad = _edge_stats(
        sliding_window_view(left, ws, axis=2)[:, :, :h], np.arange(h + 1, 2 * h + 1), ws
    )
    rmed, rmad = _edge_stats(
        sliding_window_view(right, ws, axis=2)[:, :, :h], np.arange(2 * h, h, -1), ws
    )
    med = np.concatenate([lmed, inner_med, rmed], axis=2)  # (n, J, m)
    mad = np.concatenate([lmad, inner_mad, rmad], axis=2)
    return np.moveaxis(med, 0, 1), np.moveaxis(mad, 0, 1)
