"""Command-aware parts of the conditions (docs/detector.md, "Telling motion from impact").

The detector sees the commanded position `Pd`, so it can tell when the command
itself changes abruptly: a new operator target, a hold (the command stops dead),
a resume (the command starts from rest). Such a *commanded change* is a jump of
the commanded acceleration between consecutive cycles,

    jerk[k] = |Pd[k] − 3·Pd[k−1] + 3·Pd[k−2] − Pd[k−3]| / dt²     (rad/s², per cycle)

above `grace_jerk`; with `grace_trigger = "jerk+start"` also a *start from rest*, the
command moving after three cycles unchanged (Pd[k] ≠ Pd[k−1] = Pd[k−2] = Pd[k−3]): a
scripted motion fading in from rest starts with a jerk of 0.1-0.3 rad/s², too little to
tell from a sine, while the servo's lag grows from nothing against thresholds of a joint
at rest. For `grace` s after one (the cycle of the change included):

- the joint's own conditions raise no flag: the servo's transient after the
  command's own step looks like an impact, and without the grace a hold → the
  reaction's resume → a new flag → hold would feed itself;
- every joint's effective thresholds are multiplied by `grace_scale`: the
  reaction torque of the commanded acceleration reaches the joints between the
  moving link and the base (a torso yaw carrying a swinging arm) although their
  own command is steady. An impact exceeds the thresholds many times over.

A smooth motion (the scripted sines change acceleration by < 0.1 rad/s² a
cycle) never triggers either. Streaming and batch detectors call the same
`trigger`, so they agree bit for bit.
"""

from __future__ import annotations

import numpy as np

from .config import DetectorConfig

__all__ = [
    "NEVER",
    "changes_held",
    "grace_boost",
    "grace_cycles",
    "grace_own",
    "grace_series",
    "grace_step",
    "jerk",
    "trigger",
]


def grace_cycles(cfg: DetectorConfig) -> int:
    """Cycles of grace after a commanded change, that cycle included (0: no grace)."""
    return round(cfg.grace / cfg.dt)


def jerk(p3: np.ndarray, p2: np.ndarray, p1: np.ndarray, p0: np.ndarray, dt: float) -> np.ndarray:
    """Change of the commanded acceleration, rad/s², from `Pd[k−3] .. Pd[k]` (any shape).
    NaN where an input is not finite (never a trigger)."""
    with np.errstate(invalid="ignore", over="ignore"):
        return np.abs((p0 - p3) - 3.0 * (p1 - p2)) / (dt * dt)


def trigger(
    p3: np.ndarray, p2: np.ndarray, p1: np.ndarray, p0: np.ndarray, cfg: DetectorConfig
) -> np.ndarray:
    """bool (any shape): a commanded change at the cycle of `p0`, from `Pd[k−3] .. Pd[k]`:
    the jerk above `grace_jerk`, or (`grace_trigger = "jerk+start"`) a start from rest.
    Never where an input is not finite."""
    with np.errstate(invalid="ignore"):
        hit = jerk(p3, p2, p1, p0, cfg.dt) > cfg.grace_jerk
        if cfg.grace_trigger == "jerk+start":
            hit |= (p0 != p1) & (p1 == p2) & (p2 == p3) & np.isfinite(p0)
    return np.asarray(hit)


#: A joint's newest commanded change (a cycle number) when it has had none.
NEVER = -(1 << 62)


def changes_held(pd: np.ndarray, k: int, cfg: DetectorConfig) -> np.ndarray:
    """`(n,)` int64: each joint's newest commanded change before cycle `k`, `NEVER` if
    none, among the commands held `pd` `(n, L)` (cycles k−L .. k−1, oldest first; NaN where
    not held) and no farther back than the grace reaches (`G − 1` cycles): what a detector
    knows of its past changes after a reconfigure (`Detector.reconfigure`)."""
    n = pd.shape[0]
    out = np.full(n, NEVER, dtype=np.int64)
    back = min(grace_cycles(cfg) - 1, pd.shape[1] - 3)
    if back <= 0:
        return out
    pd = pd[:, -(back + 3) :]
    hit = trigger(pd[:, :-3], pd[:, 1:-2], pd[:, 2:-1], pd[:, 3:], cfg)  # cycles k−back .. k−1
    last = back - 1 - np.argmax(hit[:, ::-1], axis=1)
    return np.where(hit.any(axis=1), k - back + last, out)


def grace_boost(own: np.ndarray, cfg: DetectorConfig) -> np.ndarray:
    """Threshold factor `(..., n)` from the own-joint grace mask `(..., n)`."""
    body = own.any(axis=-1, keepdims=True)
    return np.broadcast_to(np.where(body, cfg.grace_scale, 1.0), own.shape)


def grace_own(pd: np.ndarray, cfg: DetectorConfig) -> np.ndarray:
    """`(n,)` bool: the joints in their own grace at the newest cycle.

    `pd` `(n, G + 3)`: the commanded positions of the last `G + 3` cycles, oldest first,
    newest (this cycle) last; NaN for cycles not held (before start-up).
    """
    g = grace_cycles(cfg)
    hit = trigger(pd[:, :g], pd[:, 1 : g + 1], pd[:, 2 : g + 2], pd[:, 3 : g + 3], cfg)
    return np.asarray(np.any(hit, axis=1))


def grace_step(pd: np.ndarray, cfg: DetectorConfig) -> tuple[np.ndarray, np.ndarray]:
    """Grace at the newest cycle: `(own, boost)`, `(n,)` bool and `(n,)` threshold factor
    (`pd` as `grace_own`)."""
    own = grace_own(pd, cfg)
    return own, grace_boost(own, cfg)


def grace_series(pd: np.ndarray, cfg: DetectorConfig) -> tuple[np.ndarray, np.ndarray]:
    """`(own, boost)`, `(T, n)` each, for every cycle of a whole run `pd` `(T, n)`
    (as `grace_step` would give cycle by cycle)."""
    t_len, n = pd.shape
    g = grace_cycles(cfg)
    own = np.zeros((t_len, n), dtype=bool)
    if g > 0 and t_len >= 4:
        trig = trigger(pd[:-3], pd[1:-2], pd[2:-1], pd[3:], cfg)
        # trig[i] is cycle i + 3; cycle k is in grace iff a trigger fell on k-g+1 .. k.
        count = np.concatenate([np.zeros((1, n), dtype=np.int64), np.cumsum(trig, axis=0)])
        hi = count[1:]
        lo = np.concatenate([np.zeros((min(g, len(hi)), n), dtype=np.int64), hi[:-g]])
        own[3:] = (hi - lo[: len(hi)]) > 0
    return own, grace_boost(own, cfg)
