"""The compiled detector kernel: the conditions of spec §2-3, §6, §9 as scalar loops
(`run`), a streaming cycle's grace (`grace_any`), and the residual's compiled functions
(`detector._kernel_residual`, served from here).

Imported only by `detector._kernel` when numba is present (never import it directly).
The arithmetic is the numpy path's, operation for operation (medians as `0.5·(a+b)` of the
two middle order statistics, MADs scaled after the median, the same linear fill), so both
give the same bits; `tests/test_kernel.py` checks it. Unlike the numpy batch path, which
sorts `window × hampel_window` samples per window, each local window here is kept sorted
while it slides (one insertion and one removal per sample) and the MAD is read off the
sorted window as an order statistic of the two runs of deviations either side of the
median (`_med_mad`): O(window · hampel_window) work per recompute, no temporary arrays,
nothing proportional to history. These small sorted-window operations are written as
min/max formulas without data-dependent branches: on random torques every branch of an
insertion or a merge mispredicts half the time (branchless: a block run 22 % and a sliding
one 18 % less time). The median of the filled torque counts ranks (`_median_rank`) rather
than partitioning; a sliding window's keeps it sorted, replacing only the entries that
changed since the cycle before (`_slid_median`, `_replace`). In sliding updates the right
ends' and the centred statistics are computed for every joint at once, laid out with the
joints last so that each step vectorises (`_right_ends`, `_centred_after`).

`run` works on borrowed views of its arrays (`_borrow`: no reference count). numba counts
references to an array variable with atomic instructions, and the inlined functions bind
their array arguments anew on every call: about 30 locked increments and decrements per
joint-sample, a fifth of a sliding run's time in the profile (borrowed: a sliding batch
took 22 % less time, a block one 8 %).

State (the streaming detector's, so a batch run continues a stream exactly; also
  cmed, cmad (n, 2·cap) centred local statistics by ring column, `fresh` the first sample
  they are valid from, lastbad (n,) the newest sample with a non-finite signal, csort
  (n, ≥ hampel_window) each joint's sorted torque neighbourhood of the newest centred
  sample and csend (n,) the sample it ends at (-1: none), emed, emad (n, cap, h) the
  sliding windows' right-end statistics by first column and length, estart (n,) the first
  cycle of the joint's run of cached sliding windows (`_cached_stats`), fwin (2n, ≥ m)
  rows 2j and 2j+1: joint j's last sliding window's filled torque sorted and in sample
  order (`_slid_median`), newest (n,) int64 each joint's newest commanded change, a
  cycle (`command.NEVER`: none), vmax (n, window + 1, 6) block maxima of the samples'
  fill-independent quantities, kept in sliding updates (`_vh_push`, `_vh_read`)):
  hist  (4, n, 2·cap) ring of past samples Pc, Vc, Tc, Pd, stored twice over (column c and
        c + cap) so any run of samples is one slice; `w` is the newest sample's column.
  stf   (n, 8) held window results: T1, T2, T3, ranges ×3, median(T̂), newest T̂.
  sti   (n, 2) int64: outliers replaced, joint ready (>= 3 finite samples).
Outputs: one array per field of `Series` (leading cycle axis T), so that each is contiguous
and a chunk of cycles is a view: values, thresholds, ranges, readings (T, n, 3); excess
torque, displacement, velocity change, filtered torque (T, n); conditions (T, n, 3) bool;
collision, fault, joint ready (T, n) bool; outliers (T, n) int64 (`_kernel.FIELDS`).
"""

from __future__ import annotations

import numpy as np

from ._jit import _borrow, _opts, njit
from ._kernel import NO_RUN

# The residual's compiled functions, served from here (`_kernel.active()`).
from ._kernel_residual import (
    limit_run,
    limit_step,
    observer_step,
    residual_run,
)

__all__ = [
    "grace_any",
    "grace_rows",
    "limit_run",
    "limit_step",
    "observer_step",
    "residual_run",
    "run",
]

MAD_SCALE = 1.4826022185056018
MIN_FINITE = 3


@njit(inline="always", **_opts)
def _insert(buf, r, count, x):
    """Insert `x` into the sorted `buf[r, :count]`: entry i becomes
    max(old[i-1], min(old[i], x)), written top down (no data-dependent branch)."""
    below = buf[r, count - 1] if count > 0 else -np.inf
    buf[r, count] = max(below, x)
    for i in range(count - 1, 0, -1):
        buf[r, i] = max(buf[r, i - 1], min(buf[r, i], x))
    if count > 0:
        buf[r, 0] = min(buf[r, 0], x)


@njit(inline="always", **_opts)
def _remove(buf, r, count, x):
    """Remove one entry equal to `x` from the sorted `buf[r, :count]`: the entries below
    `x` stay, the others move down one (no data-dependent branch)."""
    for i in range(count - 1):
        y = buf[r, i]
        buf[r, i] = y if y < x else buf[r, i + 1]


@njit(inline="always", **_opts)
def _replace(buf, r, count, old, x):
    """Replace one entry equal to `old` by `x` in the sorted `buf[r, :count]`, in one
    pass: with T the entries without `old` (entry i: old[i] if below `old`, else
    old[i+1]), entry i becomes max(T[i-1], min(T[i], x)) (no data-dependent branch)."""
    below = -np.inf
    s = buf[r, 0]
    for i in range(count - 1):
        nxt = buf[r, i + 1]
        t = s if s < old else nxt
        buf[r, i] = max(below, min(t, x))
        below = t
        s = nxt
    buf[r, count - 1] = max(below, x)


@njit(inline="always", **_opts)
def _ring(x, cap):
    """`x % cap` for a column `x` of the doubled ring (0 <= x < 2·cap: no division)."""
    if 0 <= x < 2 * cap:
        return x - cap if x >= cap else x
    return x % cap


@njit(inline="always", **_opts)
def _middle_deviation_odd(s, r, na, med):
    """The `na+1`-th smallest |x − med| (1-based) of the sorted `s[r, :2·na+1]`: with
    A_i = med − s[na − i] and B_i = s[na + i − 1] − med, the min of B_na+1 and
    max(A_i, B_na+1−i), i = 1 .. na (see `_med_mad`). Indexed with unsigned integers:
    every index here is in range, and a signed one would be checked for a negative value
    (Python's from-the-end indexing) at each access."""
    row = s[r]
    best = row[np.uintp(2 * na)] - med
    for i in range(1, na + 1):
        best = min(best, max(med - row[np.uintp(na - i)], row[np.uintp(2 * na - i)] - med))
    return best


@njit(inline="always", **_opts)
def _med_mad(s, r, c):
    """Median and scaled MAD of the sorted `s[r, :c]` (the numpy path's order statistics).
    The deviations from the median rise away from it on both sides of the split
    `s[:c//2] <= med <= s[c//2:]` (`med − x` below it, `x − med` above: `|x − med|`
    exactly): two sorted runs A (below, len c//2) and B (above). Their union's order
    statistic t (1-based) is min over i + j = t of max(A_i, B_j) (A_0 = B_0 = −inf,
    entries past a run's end +inf): the MAD's two, with no data-dependent branch (the two
    middle ones of an even count in one pass: `_middle_deviations`)."""
    lo = (c - 1) // 2
    hi = c // 2
    med = 0.5 * (s[r, lo] + s[r, hi])
    na = c // 2
    if hi == lo:
        da = _middle_deviation_odd(s, r, na, med)
        return med, MAD_SCALE * (0.5 * (da + da))
    da, dv = _middle_deviations(s, r, na, med)
    return med, MAD_SCALE * (0.5 * (da + dv))


@njit(inline="always", **_opts)
def _middle_deviations(s, r, na, med):
    """The `na`-th and `na+1`-th smallest |x − med| (1-based) of the sorted `s[r, :2·na]`
    (an even count) in one pass: with A_i = med − s[na − i] and B_i = s[na + i − 1] − med
    (i = 1 .. na), the first is the min of A_na, B_na and max(A_i, B_na−i), the second the
    min of max(A_i, B_na+1−i), each A_i read once for both."""
    row = s[r]
    b_prev = row[np.uintp(2 * na - 1)] - med  # B_na
    a_na = med - row[np.uintp(0)]
    first = min(b_prev, a_na)
    b1 = row[np.uintp(na)] - med
    second = max(a_na, b1)
    for i in range(1, na):
        a = med - row[np.uintp(na - i)]
        b = row[np.uintp(2 * na - i - 1)] - med  # B_{na-i}
        first = min(first, max(a, b))
        second = min(second, max(a, b_prev))
        b_prev = b
    return first, second


# Rows of the `work` array (5, m): local median, local MAD, filled torque, outlier marks,
# sorted buffer.
MED, MAD, FILL, MARK, SORT = 0, 1, 2, 3, 4


@njit(**_opts)
def _local_stats(src, j, a, c, h, work):
    """Local median and MAD of the torques `src[2, j, a : a+c]` (windows truncated at the
    ends) into `work[MED]`, `work[MAD]`, keeping each local window sorted as it slides."""
    count = 0
    for i in range(min(h, c)):
        _insert(work, SORT, count, src[2, j, a + i])
        count += 1
    for i in range(c):
        if i + h < c:
            _insert(work, SORT, count, src[2, j, a + i + h])
            count += 1
        if i - h - 1 >= 0:
            _remove(work, SORT, count, src[2, j, a + i - h - 1])
            count -= 1
        work[MED, i], work[MAD, i] = _med_mad(work, SORT, count)


@njit(inline="always", **_opts)
def _cached_stats(hist, j, a, m, h, cmed, cmad, work, emed, emad, reuse, sliding, rmed, rmad):
    """`_local_stats` of a full finite window `hist[:, j, a : a+m]` whose interior positions
    `h .. m-1-h` have their centred statistics in `cmed`, `cmad` (same columns): only the
    truncated ends are computed, each end's windows growing by one sample from the last.

    Sliding windows meet each truncated window twice: `[s, s+L-1]` (h < L <= 2h) is a
    right-end window of the cycle whose newest sample is `s+L-1` and, `m - L` cycles later,
    a left-end window of the window starting at `s`. `sliding`: the right ends' results
    are in rows 0 .. h-1 of `rmed`, `rmad` by the newest sample's age (`_right_ends`, every
    joint at once) and are kept in `emed`, `emad` (n, cap, h) by the window's first column
    and length; `reuse`: read the left ends from there (every cycle since they were stored
    took this path)."""
    cap = emed.shape[1]
    wmed, wmad, cm, ca = work[MED], work[MAD], cmed[j], cmad[j]
    for i in range(h, m - h):  # a loop: a slice assignment broadcasts, index by index
        wmed[i], wmad[i] = cm[a + i], ca[a + i]
    if reuse:
        col = _ring(a, cap)
        for i in range(h):
            work[MED, i], work[MAD, i] = emed[j, col, i], emad[j, col, i]
    else:
        for i in range(h):
            _insert(work, SORT, i, hist[2, j, a + i])
        for i in range(h):  # left end: windows 0 .. i+h
            _insert(work, SORT, i + h, hist[2, j, a + i + h])
            work[MED, i], work[MAD, i] = _med_mad(work, SORT, i + h + 1)
    if not sliding:
        for i in range(h):
            _insert(work, SORT, i, hist[2, j, a + m - 1 - i])
    for i in range(m - 1, m - 1 - h, -1):  # right end: windows i-h .. m-1
        count = m - 1 - i + h
        if sliding:
            md, ma = rmed[m - 1 - i, j], rmad[m - 1 - i, j]
        else:
            _insert(work, SORT, count, hist[2, j, a + i - h])
            md, ma = _med_mad(work, SORT, count + 1)
        work[MED, i], work[MAD, i] = md, ma
        if sliding:  # window of length count + 1 = L from column a + i - h
            col = _ring(a + i - h, cap)
            emed[j, col, count - h], emad[j, col, count - h] = md, ma


@njit(inline="always", **_opts)
def _finite(src, j, a):
    """All four signals of sample `src[:, j, a]` finite (x − x is 0 exactly when x is)."""
    p, v, t, d = src[0, j, a], src[1, j, a], src[2, j, a], src[3, j, a]
    return ((p - p) + (v - v) + (t - t) + (d - d)) == 0.0


@njit(inline="always", **_opts)
def _finite_row(x, r, j):
    p, v, t, d = x[0][r, j], x[1][r, j], x[2][r, j], x[3][r, j]
    return ((p - p) + (v - v) + (t - t) + (d - d)) == 0.0


@njit(inline="always", **_opts)
def _window(
    hist, j, a, m, h, prm, linear, tracking, work, comp, stf, sti, finite, cached, cmed, cmad,
    sliding, k, emed, emad, estart, fwin, vmax, vr, rmed, rmad,
):  # fmt: skip
    """Window results of joint `j` from its `m` samples `hist[:, j, a : a+m]` (oldest
    first) into `stf[j]`, `sti[j]`. Non-finite samples take no part (spec §6): unless
    `finite` (every sample is), the finite ones are compacted into `comp` (4, 1, m).
    `cached`: `cmed`, `cmad` hold the centred statistics of the window's samples (used
    when the window is finite). Sliding cycle `k`: `estart[j]` is the first of the
    unbroken run of cycles up to `k` that took the cached path, which stores the
    truncated windows' statistics in `emed`, `emad` for `_cached_stats` to reuse, its
    right ends' from `rmed`, `rmad` (`_right_ends`). `vr`
    (sliding, -1: none): the cycle's phase in `vmax`'s blocks, whose maxima give the
    window's fill-independent results (`_vh_read`)."""
    if finite and cached:
        if not sliding:
            _cached_stats(hist, j, a, m, h, cmed, cmad, work, emed, emad, False, False, rmed, rmad)
        else:
            if estart[j] > k:
                estart[j] = k
            # The left ends' windows were stored at cycles k - m + h + 1 .. k - m + 2h.
            reuse = estart[j] <= k - m + h + 1
            _cached_stats(hist, j, a, m, h, cmed, cmad, work, emed, emad, reuse, True, rmed, rmad)
            _finish(hist, j, a, m, prm, linear, tracking, work, stf, sti, j, False, vmax, vr)
            stf[j, 6] = _slid_median(work, m, fwin, j, estart[j] < k)
            return
        _finish(hist, j, a, m, prm, linear, tracking, work, stf, sti, j, True, vmax, -1)
        return
    estart[j] = NO_RUN
    if finite:
        _local_stats(hist, j, a, m, h, work)
        _finish(hist, j, a, m, prm, linear, tracking, work, stf, sti, j, True, vmax, -1)
        return
    c = 0
    for i in range(m):
        if _finite(hist, j, a + i):
            for s in range(4):
                comp[s, 0, c] = hist[s, j, a + i]
            c += 1
    if c < MIN_FINITE:
        for q in range(8):
            stf[j, q] = 0.0
        sti[j, 0] = 0
        sti[j, 1] = 0
        return
    _local_stats(comp, 0, 0, c, h, work)
    _finish(comp, 0, 0, c, prm, linear, tracking, work, stf, sti, j, True, vmax, -1)


@njit(inline="always", **_opts)
def _cols_insert(srt, c, xs, n):
    """`_insert` of `xs[j]` into each column j of the sorted `srt[:c, :n]` (joints last: each
    step one loop over the joints, which the compiler vectorises)."""
    if c == 0:
        for j in range(n):
            srt[0, j] = max(-np.inf, xs[j])
        return
    for j in range(n):
        srt[c, j] = max(srt[c - 1, j], xs[j])
    for q in range(c - 1, 0, -1):
        for j in range(n):
            srt[q, j] = max(srt[q - 1, j], min(srt[q, j], xs[j]))
    for j in range(n):
        srt[0, j] = min(srt[0, j], xs[j])


@njit(inline="always", **_opts)
def _cols_med_mad(srt, cnt, n, tmp, rmed, rmad, d):
    """`_med_mad` of each column of the sorted `srt[:cnt, :n]` into `rmed[d]`, `rmad[d]`: the
    same operations in the same order (`_middle_deviation_odd`, `_middle_deviations`)."""
    med, one, two, bprev = tmp[1], tmp[2], tmp[3], tmp[4]
    lo, hi, na = (cnt - 1) // 2, cnt // 2, cnt // 2
    for j in range(n):
        med[j] = 0.5 * (srt[lo, j] + srt[hi, j])
        rmed[d, j] = med[j]
    if hi == lo:
        for j in range(n):
            one[j] = srt[2 * na, j] - med[j]
        for i in range(1, na + 1):
            for j in range(n):
                one[j] = min(one[j], max(med[j] - srt[na - i, j], srt[2 * na - i, j] - med[j]))
        for j in range(n):
            rmad[d, j] = MAD_SCALE * (0.5 * (one[j] + one[j]))
        return
    for j in range(n):
        bprev[j] = srt[2 * na - 1, j] - med[j]
        a_na = med[j] - srt[0, j]
        one[j] = min(bprev[j], a_na)
        two[j] = max(a_na, srt[na, j] - med[j])
    for i in range(1, na):
        for j in range(n):
            av = med[j] - srt[na - i, j]
            bv = srt[2 * na - i - 1, j] - med[j]
            one[j] = min(one[j], max(av, bv))
            two[j] = min(two[j], max(av, bprev[j]))
            bprev[j] = bv
    for j in range(n):
        rmad[d, j] = MAD_SCALE * (0.5 * (one[j] + two[j]))


@njit(inline="always", **_opts)
def _right_ends(hist, a, m, h, n, npad, srt, tmp, rmed, rmad):
    """Median and MAD of every joint's `h` right-end windows of the window `hist[:, :, a :
    a+m]` into rows 0 .. h-1 of `rmed`, `rmad` (h + 1, npad): row d, the window of the newest
    `h + 1 + d` samples (the local window of the sample of age d). The same insertions and
    order statistics as `_cached_stats` and `_med_mad` do joint by joint, in the same order
    (the same bits), laid out with the joints last, so that each step is one loop over the
    joints that the compiler vectorises (over `npad` >= n columns, whole vectors: the
    columns past `n` hold zeros). Leaves `srt` (2h + 1, npad) holding each joint's newest
    2h samples sorted, for `_centred_after`. `tmp` (5, npad) is scratch. Joints whose
    window is not finite get values that nothing reads."""
    xs = tmp[0]
    for c in range(2 * h):  # insert the sample of age c: count c -> c + 1
        col = a + m - 1 - c
        for j in range(n):
            xs[j] = hist[2, j, col]
        _cols_insert(srt, c, xs, npad)
        if c >= h:
            _cols_med_mad(srt, c + 1, npad, tmp, rmed, rmad, c - h)


@njit(inline="always", **_opts)
def _centred_after(hist, col, h, n, npad, srt, tmp, rmed, rmad):
    """After `_right_ends` and the push of the next sample (ring column `col`): every
    joint's centred statistics of the sample h before it (its 2h + 1 newest samples) into
    row h of `rmed`, `rmad`."""
    xs = tmp[0]
    for j in range(n):
        xs[j] = hist[2, j, col]
    _cols_insert(srt, 2 * h, xs, npad)
    _cols_med_mad(srt, 2 * h + 1, npad, tmp, rmed, rmad, h)


@njit(**_opts)
def _median(buf, r, c):
    """Median of `buf[r, :c]` (reordered): the mean of the two middle order statistics,
    found by quickselect (linear time; the values a sort would put there)."""
    k = c // 2
    lo, hi = 0, c - 1
    while lo < hi:
        pivot = buf[r, (lo + hi) // 2]
        i, j = lo, hi
        while i <= j:
            while buf[r, i] < pivot:
                i += 1
            while buf[r, j] > pivot:
                j -= 1
            if i <= j:
                buf[r, i], buf[r, j] = buf[r, j], buf[r, i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break
    upper = buf[r, k]
    if c % 2:
        return 0.5 * (upper + upper)
    lower = buf[r, 0]
    for i in range(1, k):
        lower = max(lower, buf[r, i])
    return 0.5 * (lower + upper)


@njit(**_opts)
def _median_rank(buf, r, c, scratch, sr):
    """Median of `buf[r, :c]` (unchanged): the order statistics `c//2` and `c//2 - 1` found
    by counting, for each entry, the entries below and not above it (a short window's
    counts cost less than a partition's mispredicted swaps; the values a sort would put
    there). NaN entries (no rank fits):
    `_median` of a copy in `scratch[sr]`."""
    k = c // 2
    upper = 0.0
    lower = 0.0
    got = 0
    want = 1 if c % 2 else 3  # the statistics needed: upper (1), lower (2)
    for i in range(c):
        x = buf[r, i]
        lt = 0
        le = 0
        for q in range(c):
            y = buf[r, q]
            lt += y < x
            le += y <= x
        if lt <= k and k < le:
            upper = x
            got |= 1
        if lt <= k - 1 and k - 1 < le:
            lower = x
            got |= 2
        if (got & want) == want:
            break
    if c % 2:
        if got & 1:
            return 0.5 * (upper + upper)
    elif got == 3:
        return 0.5 * (lower + upper)
    for i in range(c):
        scratch[sr, i] = buf[r, i]
    return _median(scratch, sr, c)


@njit(inline="always", **_opts)
def _slid_median(work, m, fwin, j, cont):
    """Median of the filled torque `work[FILL, :m]` of a sliding window, from the sorted
    filled window of the cycle before (row `2j` of `fwin`; row `2j + 1`: that window in
    sample order), where `cont` (the previous cycle took the cached sliding path): only
    the dropped sample, the new one and the fills that changed (near the window's ends
    and outliers) are removed and inserted. Otherwise sorted anew."""
    rs, rp = 2 * j, 2 * j + 1
    if cont:
        _replace(fwin, rs, m, fwin[rp, 0], work[FILL, m - 1])
        for i in range(m - 1):
            f = work[FILL, i]
            old = fwin[rp, i + 1]
            if f != old:
                _replace(fwin, rs, m, old, f)
    else:
        for i in range(m):
            _insert(fwin, rs, i, work[FILL, i])
    for i in range(m):
        fwin[rp, i] = work[FILL, i]
    return 0.5 * (fwin[rs, (m - 1) // 2] + fwin[rs, m // 2])


@njit(inline="always", **_opts)
def _finish(src, js, a, c, prm, linear, tracking, work, stf, sti, j, median, vmax, vr):
    """The rest of `_window` for `c` finite samples `src[:, js, a : a+c]` whose local
    median and MAD are in `work`: outliers, the filled torque, requirements, ranges.
    `vr` >= 0: the results that do not depend on the fill (T1, T2, the position and
    velocity ranges) come from `vmax` (`_vh_read`), the loop computes the others."""
    dt, n_sigmas = prm[0], prm[1]
    # Views and zero-based loops: no negative-index fix-up per access, no branch on
    # `tracking` per sample (every value here is finite: selects, not max()/min()).
    pos, vel = src[0, js, a : a + c], src[1, js, a : a + c]
    tor, des = src[2, js, a : a + c], src[3, js, a : a + c]
    lmed, lmad, fill, mark = work[MED, :c], work[MAD, :c], work[FILL, :c], work[MARK, :c]
    outl = 0
    for i in range(c):
        t = tor[i]
        fill[i] = t
        if abs(t - lmed[i]) > n_sigmas * lmad[i]:
            mark[i] = 1.0
            outl += 1
        else:
            mark[i] = 0.0
    if outl > 0:
        for i in range(c):
            if mark[i] == 0.0:
                continue
            med = lmed[i]
            if not linear:
                sign = 1.0 if tor[i] > med else -1.0
                fill[i] = med + sign * (n_sigmas * lmad[i])
                continue
            lo = i - 1
            while lo >= 0 and mark[lo] != 0.0:
                lo -= 1
            hi = i + 1
            while hi < c and mark[hi] != 0.0:
                hi += 1
            if lo >= 0 and hi < c:
                ta, tb = tor[lo], tor[hi]
                slope = (tb - ta) / (hi - lo)
                fill[i] = slope * (i - lo) + ta
            elif lo >= 0:
                fill[i] = tor[lo]
            elif hi < c:
                fill[i] = tor[hi]
            else:
                fill[i] = med
    if vr >= 0:
        _vh_read(vmax, j, vr, c, stf)
        t3 = -np.inf
        f_lo = f_hi = fill[0]
        for i in range(1, c):
            f = fill[i]
            df = abs(f - fill[i - 1])
            t3 = df if df > t3 else t3
            f_lo = f if f < f_lo else f_lo
            f_hi = f if f > f_hi else f_hi
        stf[j, 2], stf[j, 5] = t3 / dt, f_hi - f_lo
        _held(stf, sti, j, fill[c - 1], outl)
        return
    t1 = -np.inf
    if tracking:
        for i in range(1, c):
            x = abs((pos[i] - des[i]) - (pos[i - 1] - des[i - 1]))
            t1 = x if x > t1 else t1
    else:
        for i in range(1, c):
            x = abs(pos[i] - pos[i - 1])
            t1 = x if x > t1 else t1
    t2 = abs(pos[0] - des[0])
    t3 = -np.inf
    p_lo = p_hi = pos[0]
    v_lo = v_hi = vel[0]
    f_lo = f_hi = fill[0]
    for i in range(1, c):
        p = pos[i]
        e = abs(p - des[i])
        t2 = e if e > t2 else t2
        f = fill[i]
        df = abs(f - fill[i - 1])
        t3 = df if df > t3 else t3
        v = vel[i]
        p_lo = p if p < p_lo else p_lo
        p_hi = p if p > p_hi else p_hi
        v_lo = v if v < v_lo else v_lo
        v_hi = v if v > v_hi else v_hi
        f_lo = f if f < f_lo else f_lo
        f_hi = f if f > f_hi else f_hi
    stf[j, 0], stf[j, 1], stf[j, 2] = t1, t2, t3 / dt
    stf[j, 3], stf[j, 4], stf[j, 5] = p_hi - p_lo, v_hi - v_lo, f_hi - f_lo
    if median:
        stf[j, 6] = _median_rank(work, FILL, c, work, SORT)
    _held(stf, sti, j, fill[c - 1], outl)


@njit(inline="always", **_opts)
def _held(stf, sti, j, newest, outl):
    """The last of a window's results: its newest filled torque, outliers, joint ready.
    (`_finish` returns early where the block maxima give T1, T2 and the ranges: written as
    one branch with the loop, that path took 1.4 % more instructions.)"""
    stf[j, 7] = newest
    sti[j, 0] = outl
    sti[j, 1] = 1


# `vmax` (n, window + 1, 6): per joint, rows 0 .. window-1 the suffix maxima of the last
# complete block of `window` samples (blocks start at samples k with k % window == 0), row
# `window` the running maxima of the current block (van Herk / Gil-Werman), of six
# quantities of each sample: |ΔP| (or |Δ(P − Pd)| for tracking: T1 of the pair ending
# there), |P − Pd| (T2), P, −P, V, −V.


@njit(inline="always", **_opts)
def _push(hist, x, r, j, w, cap, lastbad, k):
    """Row `r` of `x` = (Pc, Vc, Tc, Pd) for joint `j` into ring column `w` (and its copy),
    noting a non-finite sample as cycle `k` in `lastbad`."""
    for s in range(4):
        hist[s, j, w] = x[s][r, j]
        hist[s, j, w + cap] = x[s][r, j]
    if not _finite_row(x, r, j):
        lastbad[j] = k


@njit(inline="always", **_opts)
def _vh_sample(hist, j, c, tracking):
    """The six `vmax` quantities of the sample in ring column `c` (>= 1)."""
    p, d, v = hist[0, j, c], hist[3, j, c], hist[1, j, c]
    if tracking:
        d1 = abs((p - d) - (hist[0, j, c - 1] - hist[3, j, c - 1]))
    else:
        d1 = abs(p - hist[0, j, c - 1])
    return d1, abs(p - d), p, -p, v, -v


@njit(inline="always", **_opts)
def _vh_push(hist, j, c, k, m, tracking, vmax):
    """Note sample `k` (ring column `c` >= m) of joint `j` in `vmax` (after its push)."""
    q = _vh_sample(hist, j, c, tracking)
    run = vmax[j, m]
    if k % m == 0:
        for i in range(6):
            run[i] = q[i]
    else:
        for i in range(6):
            run[i] = q[i] if q[i] > run[i] else run[i]
    if k % m == m - 1:  # the block is complete: its suffix maxima
        suf = vmax[j]
        for i in range(6):
            suf[m - 1, i] = q[i]
        for b in range(m - 2, -1, -1):
            qb = _vh_sample(hist, j, c - (m - 1) + b, tracking)
            for i in range(6):
                x, y = qb[i], suf[b + 1, i]
                suf[b, i] = x if x > y else y


@njit(inline="always", **_opts)
def _vh_read(vmax, j, r, m, stf):
    """T1, T2 and the position and velocity ranges of the window of the `m` samples before
    cycle `k` (`r` = k % m, every sample pushed in sliding updates since the last
    reconfigure) into `stf[j]`: the window's T2 and ranges are the last complete block
    (r = 0) or the suffix of the block before from r with the running block; T1's pairs
    end at its last m − 1 samples (r = m − 1: the running block alone)."""
    run = vmax[j, m]
    if r == 0:
        t1 = vmax[j, 1, 0]
        t2, p_hi, p_nlo, v_hi, v_nlo = run[1], run[2], run[3], run[4], run[5]
    else:
        suf = vmax[j, r]
        if r == m - 1:
            t1 = run[0]
        else:
            x = vmax[j, r + 1, 0]
            t1 = x if x > run[0] else run[0]
        t2 = suf[1] if suf[1] > run[1] else run[1]
        p_hi = suf[2] if suf[2] > run[2] else run[2]
        p_nlo = suf[3] if suf[3] > run[3] else run[3]
        v_hi = suf[4] if suf[4] > run[4] else run[4]
        v_nlo = suf[5] if suf[5] > run[5] else run[5]
    stf[j, 0], stf[j, 1] = t1, t2
    stf[j, 3], stf[j, 4] = p_hi - (-p_nlo), v_hi - (-v_nlo)


@njit(inline="always", **_opts)
def _fz(x):
    return x if x - x == 0.0 else 0.0


@njit(inline="always", **_opts)
def _trigger(p0, p1, p2, p3, dd, jerk_max, start):
    """A commanded change at the cycle of `p0` from Pd[k] .. Pd[k−3] (spec §9,
    `detector.command.trigger`); `dd` = dt²."""
    jerk = abs((p0 - p3) - 3.0 * (p1 - p2)) / dd
    return jerk > jerk_max or (start and p0 != p1 and p1 == p2 and p2 == p3 and p0 - p0 == 0.0)


@njit(**_opts)
def grace_any(hist, w, q_des, newest, k, prm, iprm):
    """Some joint in its own grace at cycle `k` (`Detector._own_grace(...).any()`), from
    each joint's newest commanded change before it (`newest`), the ring `hist` whose newest
    column is `w` and this cycle's commands `q_des` (n,), before the cycle is pushed (its
    change is noted by `run`); `prm`, `iprm` as `run`'s."""
    base = w + hist.shape[2] // 2 + 1
    g, start, dd = iprm[5], iprm[6] != 0, prm[0] * prm[0]
    for j in range(q_des.shape[0]):
        p1, p2, p3 = hist[3, j, base - 1], hist[3, j, base - 2], hist[3, j, base - 3]
        if newest[j] > k - g or _trigger(q_des[j], p1, p2, p3, dd, prm[8], start):
            return True
    return False


@njit(**_opts)
def grace_rows(q_des, dt, jerk_max, g, start, out):
    """`out` (T,) bool: some joint in its own grace at each cycle of a run (spec §9;
    `command.grace_series(...)[0].any(axis=1)`), from `q_des` (T, n)."""
    n_cycles, n = q_des.shape
    dd = dt * dt
    newest = np.full(n, -(1 << 62), dtype=np.int64)
    for k in range(n_cycles):
        body = False
        for j in range(n):
            if k >= 3:
                p0, p1, p2, p3 = q_des[k, j], q_des[k - 1, j], q_des[k - 2, j], q_des[k - 3, j]
                if _trigger(p0, p1, p2, p3, dd, jerk_max, start):
                    newest[j] = k
            body = body or newest[j] > k - g
        out[k] = body


@njit(**_opts)
def run(
    hist,
    w,
    k0,
    stale,
    x,
    prm,
    iprm,
    sliding,
    stf,
    sti,
    cmed,
    cmad,
    fresh,
    lastbad,
    csort,
    csend,
    emed,
    emad,
    estart,
    fwin,
    newest,
    vmax,
    values,
    thresholds,
    ranges,
    readings,
    excess,
    disp,
    dvel,
    filt,
    conditions,
    collision,
    fault,
    jready,
    outliers,
):
    """Cycles `k0 .. k0+T-1`, `k = k0 + r` for the rows `r` of `x` = (Pc, Vc, Tc, Pd), each
    (T, n), into outputs with a leading `T` axis, zeroed by the caller: per cycle, every
    joint's outputs into row `r`, then the sample pushed into the ring and the centred
    statistics of sample `k - h` computed. The entry point of the conditions (one
    compilation serves streaming and batch); all the rows in one call (a call per cycle,
    passing two dozen arrays, cost 12 % of a block-mode run). Returns the newest column.

    `prm` float64: dt, n_sigmas, scale ×3, floor ×3, grace_jerk, grace_scale.
    `iprm` int64: window, h, linear fill, tracking, fusion need (1-3), grace cycles G,
    a start from rest is a commanded change (`detector.command.trigger`).
    """
    n = x[0].shape[1]
    cap = hist.shape[2] // 2
    m, h, linear, tracking, need, g = iprm[0], iprm[1], iprm[2], iprm[3], iprm[4], iprm[5]
    start = iprm[6] != 0
    dt = prm[0]
    work_own = np.empty((5, m))  # scratch of `_window`
    comp_own = np.empty((4, 1, m))
    work, comp = _borrow(work_own), _borrow(comp_own)
    # `_right_ends`' scratch and results, joints last
    # (padded to whole vectors of 8 joints: no scalar remainder in their loops)
    npad = (n + 7) // 8 * 8
    srt_own, tmp_own = np.zeros((2 * h + 1, npad)), np.zeros((5, npad))
    rmed_own, rmad_own = np.zeros((h + 1, npad)), np.zeros((h + 1, npad))
    srt, tmp, rmed, rmad = _borrow(srt_own), _borrow(tmp_own), _borrow(rmed_own), _borrow(rmad_own)
    hist, prm, stf, sti = _borrow(hist), _borrow(prm), _borrow(stf), _borrow(sti)
    cmed, cmad, lastbad = _borrow(cmed), _borrow(cmad), _borrow(lastbad)
    csort, csend, emed, emad = _borrow(csort), _borrow(csend), _borrow(emed), _borrow(emad)
    estart, fwin, newest = _borrow(estart), _borrow(fwin), _borrow(newest)
    vmax = _borrow(vmax)
    x = (_borrow(x[0]), _borrow(x[1]), _borrow(x[2]), _borrow(x[3]))
    values, thresholds, ranges = _borrow(values), _borrow(thresholds), _borrow(ranges)
    readings, excess, disp, dvel = _borrow(readings), _borrow(excess), _borrow(disp), _borrow(dvel)
    filt, conditions, collision = _borrow(filt), _borrow(conditions), _borrow(collision)
    fault, jready, outliers = _borrow(fault), _borrow(jready), _borrow(outliers)
    own = np.zeros(n, dtype=np.bool_)  # the joints in their own grace
    # `newest`: each joint's newest commanded change (a cycle), noted as each cycle comes:
    # one test per joint and cycle, and a grace may reach back past the ring.
    dd = dt * dt
    for r in range(x[0].shape[0]):
        k = k0 + r
        if g > 0:
            base = w + cap + 1  # column after the newest held sample
            for j in range(n):
                p1, p2, p3 = hist[3, j, base - 1], hist[3, j, base - 2], hist[3, j, base - 3]
                if _trigger(x[3][r, j], p1, p2, p3, dd, prm[8], start):
                    newest[j] = k
        if sliding:
            recompute, offset = True, 0
        else:
            offset = k % m
            recompute = offset == 0 or stale
        if k >= m:
            stale = False
        w_next = (w + 1) % cap
        right = False  # `_right_ends` ran this cycle
        if k >= m:
            body = False
            if g > 0:  # a commanded change on cycles k-G+1 .. k (spec §9)
                for j in range(n):
                    own[j] = newest[j] > k - g
                    body = body or own[j]
            boost = prm[9] if (body and prm[9] != 1.0) else 1.0
            a = w + cap + 1 - offset - m  # first column of the window
            # The interior samples' centred statistics were computed by this kernel with this
            # hampel_window (`fresh`: the first sample pushed since the last reconfigure).
            cached = k - offset - m + 2 * h >= fresh
            # Every sample of the window noted in `vmax` with these settings.
            vr = k % m if (sliding and k - m >= fresh) else -1
            right = sliding and cached
            if right:  # the cached windows' right ends, every joint at once
                _right_ends(hist, a, m, h, n, npad, srt, tmp, rmed, rmad)
            for j in range(n):
                if recompute:
                    _window(
                        hist,
                        j,
                        a,
                        m,
                        h,
                        prm,
                        linear,
                        tracking,
                        work,
                        comp,
                        stf,
                        sti,
                        lastbad[j] < k - offset - m,
                        cached,
                        cmed,
                        cmad,
                        sliding,
                        k,
                        emed,
                        emad,
                        estart,
                        fwin,
                        vmax,
                        vr,
                        rmed,
                        rmad,
                    )
                pos, vel, tau, des = x[0][r, j], x[1][r, j], x[2][r, j], x[3][r, j]
                ppos, pvel, ptau, pdes = hist[0, j, w], hist[1, j, w], hist[2, j, w], hist[3, j, w]
                bad = ((pos - pos) + (vel - vel) + (tau - tau) + (des - des)) != 0.0
                ready = sti[j, 1] == 1
                count = 0
                for c in range(3):
                    if c == 0:
                        v = abs((pos - des) - (ppos - pdes)) if tracking else abs(pos - ppos)
                    elif c == 1:
                        v = abs(pos - des)
                    else:
                        v = abs(tau - ptau) / dt
                    ok = v - v == 0.0
                    values[r, j, c] = v if ok else 0.0
                    thr = 0.0
                    if ready:
                        s = stf[j, c] * prm[2 + c]
                        thr = s if (s != s or s > prm[5 + c]) else prm[5 + c]
                        thr = thr * boost
                    thresholds[r, j, c] = thr
                    hit = ok and ready and not bad and v > thr
                    conditions[r, j, c] = hit
                    count += hit
                collision[r, j] = count >= need and not (g > 0 and own[j])
                fault[r, j] = bad
                jready[r, j] = ready
                outliers[r, j] = sti[j, 0] if ready else 0
                for q in range(3):
                    ranges[r, j, q] = stf[j, 3 + q] if ready else 0.0
                readings[r, j, 0], readings[r, j, 1], readings[r, j, 2] = (
                    _fz(tau),
                    _fz(pos),
                    _fz(vel),
                )
                disp[r, j] = _fz(pos - des)
                dvel[r, j] = _fz(vel - pvel)
                excess[r, j] = _fz(tau - stf[j, 6]) if ready else 0.0
                filt[r, j] = stf[j, 7] if ready else 0.0
        else:
            for j in range(n):
                fault[r, j] = not _finite_row(x, r, j)
        # The push, with the sample noted in `vmax` in sliding updates: one loop per mode
        # (a second loop over the joints costs a sliding cycle 2 % more instructions, a
        # test per joint a block cycle 2 %).
        if sliding:
            for j in range(n):
                _push(hist, x, r, j, w_next, cap, lastbad, k)
                _vh_push(hist, j, w_next + cap, k, m, tracking, vmax)
        else:
            for j in range(n):
                _push(hist, x, r, j, w_next, cap, lastbad, k)
        # Centred statistics of sample k - h, whose neighbourhood k-2h .. k is now complete,
        # from the joint's sorted neighbourhood `csort[j]` slid by one sample (rebuilt after a
        # gap). A neighbourhood holding a non-finite sample is skipped: only finite windows,
        # which hold the whole neighbourhood of each interior sample, read the cache.
        centre = (w_next - h) % cap
        a = w_next + cap - 2 * h
        ws = 2 * h + 1
        # Block windows start at multiples of m, so a block update reads the statistics of
        # the samples at positions h .. m-1-h of their block only: skip the others (40 % of
        # this work at the paper's sizes; the next needed one rebuilds its neighbourhood).
        phase = (k - h) % m
        needed = sliding or (h <= phase and phase < m - h)
        if right:  # every joint's from the right ends' sorted samples and this one
            _centred_after(hist, w_next + cap, h, n, npad, srt, tmp, rmed, rmad)
        for j in range(n):
            if k < 2 * h or lastbad[j] >= k - 2 * h or not needed:
                csend[j] = -1
                continue
            if right:  # `csort` not kept up: the next cycle without rebuilds it
                csend[j] = -1
                md, ma = rmed[h, j], rmad[h, j]
                cmed[j, centre], cmed[j, centre + cap] = md, md
                cmad[j, centre], cmad[j, centre + cap] = ma, ma
                continue
            if csend[j] == k - 1:
                _replace(csort, j, ws, hist[2, j, a - 1], hist[2, j, a + 2 * h])
            else:
                for i in range(ws):
                    _insert(csort, j, i, hist[2, j, a + i])
            csend[j] = k
            md, ma = _med_mad(csort, j, ws)
            cmed[j, centre], cmed[j, centre + cap] = md, md
            cmad[j, centre], cmad[j, centre + cap] = ma, ma

        w = w_next
    work_own[0, 0] = comp_own[0, 0, 0] = 0.0  # alive until here
    srt_own[0, 0] = tmp_own[0, 0] = rmed_own[0, 0] = rmad_own[0, 0] = 0.0
    return w
