"""The momentum residual compiled (spec §8): in batch its two recursions over cycles
(`gate_run`, `observer_run`: `detector.residual.residual_series`); streaming, one cycle of
the observer (`observer_step`: `ResidualObserver.step`) and of its limit and flag
(`limit_step`: the recent peak, `adaptive_limit`, `residual_flags`).

Imported by `detector._kernel_impl` (numba present). The arithmetic is the numpy path's,
operation for operation, so both give the same values (`tests/test_kernel.py`). What it
saves is the streaming step's two dozen small numpy calls a cycle: at 1 kHz with the
simulator's settings they took about 100 µs of a 140 µs `Detector.step`.
"""

from __future__ import annotations

import numpy as np

from ._jit import _opts, njit


@njit(**_opts)
def gate_run(tau, pred, gate, max_gated, out):
    """The servo gate over a run (`residual.gate_torque` row by row, from no reading kept
    and no run): `tau`, `pred` (T, n), `gate` (n,); the gated torques into `out`."""
    n_cycles, n = tau.shape
    for j in range(n):
        kept = np.nan
        run = 0
        g = gate[j]
        for k in range(n_cycles):
            t, p = tau[k, j], pred[k, j]
            bad = abs(t - p) > g and abs(t - kept) > g and run < max_gated
            out[k, j] = p if bad else t
            if not bad and t - t == 0.0:
                kept = t
            run = run + 1 if bad else 0


@njit(**_opts)
def observer_run(upd, e, a, out):
    """The observer's recursion `r = a·r + (1 − a)·e` where `upd`, else held, from r = 0:
    `upd`, `e` (T, n); `r` of each row into `out` (T, n)."""
    n_cycles, n = e.shape
    b = 1.0 - a
    for j in range(n):
        r = 0.0
        for k in range(n_cycles):
            if upd[k, j]:
                r = a * r + b * e[k, j]
            out[k, j] = r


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
    b = 1.0 - a
    scratch = np.empty(w)
    for j in range(n):
        t = x[2, j]
        if gate_mode > 0:
            g = servo[0, j]
            law = _law(servo, j, x[0, j], x[1, j], x[3, j])
            bad = abs(t - law) > g and abs(t - kept[j]) > g and run[j] < max_gated
            if not bad and t - t == 0.0:
                kept[j] = t
            run[j] = run[j] + 1 if bad else 0
            gated = law if bad else t
            t = law if (gate_mode == 2 and abs(t - law) <= g) else gated
        for i in range(w - 1):
            buf[0, i, j], buf[1, i, j], buf[2, i, j] = (
                buf[0, i + 1, j],
                buf[1, i + 1, j],
                buf[2, i + 1, j],
            )
        buf[0, w - 1, j], buf[1, w - 1, j], buf[2, w - 1, j] = t, p[j], beta[j]
        pc, bc = buf[1, w - 1 - d, j], buf[2, w - 1 - d, j]
        ok = count >= w and (pc - pc) + (bc - bc) == 0.0
        for i in range(w):
            ok = ok and buf[0, i, j] - buf[0, i, j] == 0.0
        valid[j] = ok
        if ok and state[2, j] != 0.0:
            e = (pc - state[1, j]) / dt - _median_of(buf, j, w, scratch) + bc
            state[0, j] = a * state[0, j] + b * e
        if ok:
            state[1, j] = pc
        state[2, j] = 1.0 if ok else 0.0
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
