"""The simulator's compiled per-cycle arithmetic (numba): the motion smoother's update.

Imported only by `sim._kernel` when numba is present (never import it directly). The
arithmetic is `sim.motions.Smoother`'s numpy path, operation for operation (a clip is
max-then-min, `sign(0) = 0`, no fused multiply-add: numba compiles without fast-math), so
both give the same bits; `tests/test_sim_kernel.py` checks it on random goals.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit as _numba_njit


def _njit(fn: Callable) -> Any:
    """numba.njit, compiled code cached on disk where writable (else once per process)."""
    try:
        return _numba_njit(cache=True, nogil=True, error_model="numpy")(fn)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return _numba_njit(cache=False, nogil=True, error_model="numpy")(fn)


@_njit
def smooth(goal, state, prm, has_prev):  # pragma: no cover - compiled
    """One `Smoother.update` in place. ``goal`` (n,) rad; ``state`` (3, n): q, v, previous
    clipped goal (written: the new q, v and this clipped goal); ``prm`` (8, n): lower,
    upper, 2·amax, vmax, −vmax, amax·dt, −amax·dt, dt; ``has_prev``: row 2 holds a goal.
    Returns False when at rest on the goal (q, v untouched)."""
    n = goal.shape[0]
    lo, hi = prm[0], prm[1]
    at_rest = True
    for i in range(n):
        g = goal[i]
        g = g if g >= lo[i] or np.isnan(g) else lo[i]  # np.maximum: NaN propagates
        g = g if g <= hi[i] or np.isnan(g) else hi[i]
        if state[1, i] != 0.0 or g != state[0, i]:
            at_rest = False
    if at_rest:
        for i in range(n):
            g = goal[i]
            g = g if g >= lo[i] or np.isnan(g) else lo[i]
            state[2, i] = g if g <= hi[i] or np.isnan(g) else hi[i]
        return False
    for i in range(n):
        g = goal[i]
        g = g if g >= lo[i] or np.isnan(g) else lo[i]
        g = g if g <= hi[i] or np.isnan(g) else hi[i]
        q, v, dt = state[0, i], state[1, i], prm[7, i]
        e = g - q
        a = abs(e)
        c = np.sqrt(prm[2, i] * a)
        r = a / dt
        m = c if c <= r or np.isnan(c) else r  # np.minimum
        sg = 1.0 if e > 0.0 else (-1.0 if e < 0.0 else (0.0 if e == 0.0 else e))
        vt = sg * m
        if has_prev:
            vt = vt + (g - state[2, i]) / dt
        vt = vt if vt >= prm[4, i] or np.isnan(vt) else prm[4, i]
        vt = vt if vt <= prm[3, i] or np.isnan(vt) else prm[3, i]
        dv = vt - v
        dv = dv if dv >= prm[6, i] or np.isnan(dv) else prm[6, i]
        dv = dv if dv <= prm[5, i] or np.isnan(dv) else prm[5, i]
        v = v + dv
        x = q + v * dt
        x = x if x >= lo[i] or np.isnan(x) else lo[i]
        state[0, i] = x if x <= hi[i] or np.isnan(x) else hi[i]
        state[1, i] = v
        state[2, i] = g
    return True


@_njit
def sense(qpos, qvel, force, idx, true, noise, u0, prm, meas):  # pragma: no cover - compiled
    """`SensorModel.read_state` after the draws: gather the true state into ``true``
    (3, n): ``qpos[idx[0]]``, ``qvel[idx[1]]``, ``force[idx[2]]``; then ``meas`` (3, n) =
    rint(true·inv_lsb + sigma·noise)·lsb (``prm`` (10, n): rows 0-2 inv_lsb, 3-5 sigma,
    6-8 lsb, 9 glitch rate). Returns how many ``u0 < glitch rate`` (n,): glitches occur."""
    n = true.shape[1]
    glitches = 0
    for i in range(n):
        true[0, i] = qpos[idx[0, i]]
        true[1, i] = qvel[idx[1, i]]
        true[2, i] = force[idx[2, i]]
        if u0[i] < prm[9, i]:
            glitches += 1
    for r in range(3):
        for i in range(n):
            s = true[r, i] * prm[r, i] + prm[3 + r, i] * noise[r, i]
            meas[r, i] = np.rint(s) * prm[6 + r, i]
    return glitches
