"""The momentum residual compiled (spec §8), the numpy path's arithmetic operation for
operation, so both give the same values (`tests/test_kernel.py`). Imported by
`detector._kernel_impl` (numba present).

- Streaming, one cycle of the observer (`observer_step`: `ResidualObserver.step`) and of
  its limit and flag (`limit_step`): on the numpy path these were two dozen small numpy
  calls a cycle, about 100 µs of a 150 µs `Detector.step` at 1 kHz with the simulator's
  settings.
- In batch, a whole run in one pass cycle after cycle (`residual_run`:
  `residual.residual_series`) and its limit and flag (`limit_run`, with
  `_kernel_impl.grace_rows`: what `detector.batch` computes with `recent_peak`,
  `residual_limit`, `residual_flags`), every `(T, n)` array read in memory order.
"""

from __future__ import annotations

import numpy as np

from ._jit import _opts, njit


@njit(inline="always", **_opts)
def _law(servo, j, q, qd, q_des):
    """`_Servo.predict` of joint `j`: clip(kp·(q_des − q) − kv·q̇, ±limit) (NaN stays)."""
    law = servo[1, j] * (q_des - q) - servo[2, j] * qd
    lim = servo[3, j]
    if law < -lim:
        law = -lim
    if law > lim:
        law = lim
    return law


@njit(inline="always", **_opts)
def _observed(t, law, g, gate_mode, max_gated, kept, run, j):
    """The torque the observer integrates for joint `j`'s reading `t` (`gate_torque`, then
    `servo_torque` when `gate_mode` is 2), the gate's `kept` and `run` updated."""
    bad = abs(t - law) > g and abs(t - kept[j]) > g and run[j] < max_gated
    if not bad and t - t == 0.0:
        kept[j] = t
    run[j] = run[j] + 1 if bad else 0
    gated = law if bad else t
    return law if (gate_mode == 2 and abs(t - law) <= g) else gated


@njit(inline="always", **_opts)
def _observe(buf, j, w, pc, bc, full, state, a, dt, scratch):
    """One update of joint `j`'s observer (`state` rows r, p_prev, has_prev) from the
    centre's momentum `pc` and β `bc` and the median of the torques in `buf`; whether it
    was valid (`full`: the median window is full, and every input finite)."""
    ok = full and (pc - pc) + (bc - bc) == 0.0
    for i in range(w):
        ok = ok and buf[0, i, j] - buf[0, i, j] == 0.0
    if ok and state[2, j] != 0.0:
        e = (pc - state[1, j]) / dt - _median_of(buf, j, w, scratch) + bc
        state[0, j] = a * state[0, j] + (1.0 - a) * e
    if ok:
        state[1, j] = pc
    state[2, j] = 1.0 if ok else 0.0
    return ok


@njit(inline="always", **_opts)
def _median_of(buf, j, w, scratch):
    """Median of the finite `buf[0, :w, j]` (odd `w`): `residual.median_window`'s value."""
    if w == 1:
        return buf[0, 0, j]
    if w == 3:
        a, b, c = buf[0, 0, j], buf[0, 1, j], buf[0, 2, j]
        return max(min(a, b), min(max(a, b), c))
    for i in range(w):  # insertion sort of a handful of samples
        x = buf[0, i, j]
        s = i
        while s > 0 and scratch[s - 1] > x:
            scratch[s] = scratch[s - 1]
            s -= 1
        scratch[s] = x
    return scratch[w // 2]


@njit(**_opts)
def observer_step(
    x, p, beta, servo, gate_mode, max_gated, buf, kept, run, state, count, a, dt, r_out, valid
):
    """One cycle of `ResidualObserver.step` for `n` joints, in place.

    `x` (4, n): q, q̇, τ, q_des; `p`, `beta` (n,); `servo` (4, n): gate, kp, kv, limit
    (inf: none); `gate_mode` 0 no gate, 1 the gated reading, 2 the servo law's torque (at most
    `max_gated` readings replaced in a row);
    `buf` (3, w, n) τ̃, p, β oldest first; `kept` (n,), `run` (n,) int64: the gate's;
    `state` (3, n): r, p_prev, has_prev (1.0 / 0.0); `count` cycles pushed, this one
    included; `a` = exp(−K·dt). Writes `r` into `r_out` and whether each joint updated into
    `valid` (n,) bool.
    """
    n = p.shape[0]
    w = buf.shape[1]
    d = (w - 1) // 2
    scratch = np.empty(w)
    for j in range(n):
        t = x[2, j]
        if gate_mode > 0:
            law = _law(servo, j, x[0, j], x[1, j], x[3, j])
            t = _observed(t, law, servo[0, j], gate_mode, max_gated, kept, run, j)
        for i in range(w - 1):
            buf[0, i, j], buf[1, i, j], buf[2, i, j] = (
                buf[0, i + 1, j],
                buf[1, i + 1, j],
                buf[2, i + 1, j],
            )
        buf[0, w - 1, j], buf[1, w - 1, j], buf[2, w - 1, j] = t, p[j], beta[j]
        pc, bc = buf[1, w - 1 - d, j], buf[2, w - 1 - d, j]
        valid[j] = _observe(buf, j, w, pc, bc, count >= w, state, a, dt, scratch)
        r_out[j] = state[0, j]


@njit(**_opts)
def limit_step(ring, i, have, cycles, r, valid, static, c, floor, adapt, limit, flag):
    """One cycle of the residual's limit and flag (`Detector._limit`, `residual_flags`).

    `ring` (S, n): the recent peak's |r| of the last S = cycles + guard outputs, the next
    write at row `i` (the oldest); `have`: S outputs were pushed; `adapt`: the adaptive
    limit applies this cycle (on, and no joint in grace). `limit` (n,) ←
    min(static, max(floor, c·P)) with P the largest of the `cycles` rows from `i` on (the
    peak before this push), else `static`; then |r| is pushed at row `i` and `flag` (n,)
    ← valid & (|r| > limit).
    """
    size, n = ring.shape
    if have and adapt:
        peak = np.full(n, -np.inf)
        for s in range(cycles):
            row = i + s
            if row >= size:
                row -= size
            for j in range(n):
                v = ring[row, j]
                peak[j] = v if v > peak[j] else peak[j]
        for j in range(n):
            cp = c * peak[j]
            low = cp if cp > floor else floor
            limit[j] = low if low < static[j] else static[j]
    else:
        for j in range(n):
            limit[j] = static[j]
    for j in range(n):
        m = abs(r[j])
        ring[i, j] = m
        flag[j] = valid[j] and m > limit[j]


@njit(**_opts)
def residual_run(q, qd, tau, q_des, p, beta, servo, gate_mode, max_gated, w, a, dt, r_out, valid):
    """`residual.residual_series` over a whole run in one pass, cycle after cycle (every
    `(T, n)` array read row by row, in memory order): the servo gate and the observer's
    torque as `observer_step`, the glitch median of the `w` newest torques, the observer.
    Arguments as `observer_step`'s, each signal `(T, n)`; `r_out`, `valid` `(T, n)`, the
    output at cycle k the observer's value for cycle k − (w − 1) / 2."""
    n_cycles, n = tau.shape
    d = (w - 1) // 2
    kept = np.full(n, np.nan)
    run = np.zeros(n, dtype=np.int64)
    state = np.zeros((3, n))  # r, p_prev, has_prev
    buf = np.full((1, w, n), np.nan)  # the newest w torques, by cycle modulo w
    scratch = np.empty(w)
    for k in range(n_cycles):
        row = k % w
        for j in range(n):
            t = tau[k, j]
            if gate_mode > 0:
                law = _law(servo, j, q[k, j], qd[k, j], q_des[k, j])
                t = _observed(t, law, servo[0, j], gate_mode, max_gated, kept, run, j)
            buf[0, row, j] = t
        c = max(k - d, 0)
        for j in range(n):
            full = k >= w - 1
            valid[k, j] = _observe(buf, j, w, p[c, j], beta[c, j], full, state, a, dt, scratch)
            r_out[k, j] = state[0, j]


@njit(**_opts)
def limit_run(r, valid, static, cycles, guard, c, floor, grace, limit, flag):
    """The residual's limit and flag over a whole run (`residual.recent_peak`,
    `residual_limit`, `residual_flags`): `r`, `valid` (T, n), `static` (n,), `grace` (T,)
    bool (some joint in grace); `cycles` 0: the static limit throughout.

    P at cycle k, the largest |r| of the W = `cycles` outputs from s = k − guard − W on, is
    max(suffix[s], prefix[s + W − 1]) over blocks of W outputs (van Herk / Gil-Werman: the
    window spans at most two blocks; suffix the largest from an output to its block's end,
    prefix from its block's start): three maxima per output and no branch on the data.
    The suffixes of one block at a time, (W, n) of scratch."""
    n_cycles, n = r.shape
    lag = cycles + guard
    suffix = np.zeros((max(cycles, 1), n))
    prefix = np.zeros(n)
    for k in range(n_cycles):
        adapt = cycles > 0 and k >= lag and not grace[k]
        e = k - guard - 1  # the newest output of the window, s + W − 1
        if cycles > 0 and e >= 0:
            start = e % cycles == 0
            for j in range(n):
                v = abs(r[e, j])
                prefix[j] = v if (start or v > prefix[j]) else prefix[j]
        s = k - lag
        if cycles > 0 and s >= 0 and s % cycles == 0:  # the block of outputs s .. s + W − 1
            top = min(cycles, n_cycles - s)
            for i in range(top - 1, -1, -1):
                for j in range(n):
                    v = abs(r[s + i, j])
                    if i < top - 1:
                        nxt = suffix[i + 1, j]
                        v = nxt if nxt > v else v
                    suffix[i, j] = v
        for j in range(n):
            lim = static[j]
            if adapt:
                suf = suffix[s % cycles, j]
                peak = suf if suf > prefix[j] else prefix[j]
                cp = c * peak
                low = cp if cp > floor else floor
                lim = low if low < lim else lim
            limit[k, j] = lim
            flag[k, j] = valid[k, j] and abs(r[k, j]) > lim
