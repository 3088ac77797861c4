"""A literal, loop-by-loop reading of shared/spec/detector.md, for tests only.

Slow and obvious on purpose: the vectorised detector must agree with it.
"""

import math

import numpy as np

C = 1.4826022185056018


def median(xs):
    s = sorted(xs)
    n = len(s)
    return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


def hampel(t, ws, n_sigmas, fill):
    m, h = len(t), (ws - 1) // 2
    meds, mads, out = [], [], []
    for i in range(m):
        local = t[max(0, i - h) : min(m - 1, i + h) + 1]
        med = median(local)
        meds.append(med)
        mads.append(C * median([abs(v - med) for v in local]))
        out.append(abs(t[i] - med) > n_sigmas * mads[-1])
    filt = list(t)
    for i in range(m):
        if not out[i]:
            continue
        if fill == "clip":
            filt[i] = meds[i] + math.copysign(1.0, t[i] - meds[i]) * (n_sigmas * mads[i])
            continue
        a = next((j for j in range(i - 1, -1, -1) if not out[j]), None)
        b = next((j for j in range(i + 1, m) if not out[j]), None)
        if a is not None and b is not None:
            filt[i] = (t[b] - t[a]) / (b - a) * (i - a) + t[a]
        elif a is not None:
            filt[i] = t[a]
        elif b is not None:
            filt[i] = t[b]
        else:
            filt[i] = meds[i]
    return filt, sum(out)


def reference(q, qd, tau, q_des, cfg):
    """Per cycle: (ready, collision (n,), conditions (n,3), thresholds (n,3), fault (n,))."""
    T, n = q.shape
    m, dt = cfg.window, cfg.dt
    rows = []
    for k in range(T):
        fault = [not all(math.isfinite(s[k, j]) for s in (q, qd, tau, q_des)) for j in range(n)]
        if k < m:
            rows.append((False, [False] * n, [[False] * 3] * n, [[0.0] * 3] * n, fault))
            continue
        if cfg.update == "block":
            hi = m * (k // m) - 1
        else:
            hi = k - 1
        lo = hi - m + 1
        col, conds, thrs = [], [], []
        for j in range(n):
            idx = [
                i
                for i in range(lo, hi + 1)
                if all(math.isfinite(s[i, j]) for s in (q, qd, tau, q_des))
            ]
            if len(idx) < 3 or fault[j]:
                col.append(False)
                conds.append([False] * 3)
                thrs.append([0.0] * 3 if len(idx) < 3 else None)
                if thrs[-1] is None:
                    thrs[-1] = _thr(q, tau, q_des, idx, j, cfg)
                continue
            thr = _thr(q, tau, q_des, idx, j, cfg)
            v = [
                abs(q[k, j] - q[k - 1, j]),
                abs(q[k, j] - q_des[k, j]),
                abs(tau[k, j] - tau[k - 1, j]) / dt,
            ]
            c = [bool(math.isfinite(v[i]) and v[i] > thr[i]) for i in range(3)]
            need = {"all": 3, "majority": 2, "any": 1}[cfg.fusion]
            col.append(sum(c) >= need)
            conds.append(c)
            thrs.append(thr)
        rows.append((True, col, conds, thrs, fault))
    return rows


def _thr(q, tau, q_des, idx, j, cfg):
    p = [q[i, j] for i in idx]
    d = [q_des[i, j] for i in idx]
    filt, _ = hampel([tau[i, j] for i in idx], cfg.hampel_window, cfg.n_sigmas, cfg.fill)
    raw = [
        max(abs(p[i] - p[i - 1]) for i in range(1, len(p))),
        max(abs(a - b) for a, b in zip(p, d)),
        max(abs(filt[i] - filt[i - 1]) / cfg.dt for i in range(1, len(filt))),
    ]
    return [max(cfg.scale[c] * raw[c], cfg.floor[c]) for c in range(3)]


def as_arrays(rows):
    ready = np.array([r[0] for r in rows])
    col = np.array([r[1] for r in rows], dtype=bool)
    conds = np.array([r[2] for r in rows], dtype=bool)
    thr = np.array([r[3] for r in rows], dtype=float)
    fault = np.array([r[4] for r in rows], dtype=bool)
    return ready, col, conds, thr, fault
