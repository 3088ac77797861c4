"""The Identification layer (paper Eq. 5-9, spec §3-4), for any leading shape.

`cur` and `prev` stack the four signals on axis 0: `(4, ..., n)` = Pc, Vc, Tc,
Pd. Shared by the streaming and the batch detector so they agree bit for bit.
"""

from __future__ import annotations

import numpy as np

from .config import DetectorConfig


def fuse(conditions: np.ndarray, fusion: str) -> np.ndarray:
    """Final flag (FDMC) from the condition bits `(..., 3)`."""
    count = conditions.sum(axis=-1)
    need = {"all": 3, "majority": 2, "any": 1}[fusion]
    return count >= need


def _thresholds(raw: np.ndarray, cfg: DetectorConfig, boost: np.ndarray | None) -> np.ndarray:
    """Effective thresholds `(..., n, 3)`: `max(scale·T, floor)`, times `boost` `(..., n)`."""
    thresholds = np.maximum(raw * np.asarray(cfg.scale), np.asarray(cfg.floor))
    if boost is not None:
        thresholds = thresholds * boost[..., None]
    return thresholds


def _finite_or_zero(x: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(x), x, 0.0)


def identify(
    cur: np.ndarray,
    prev: np.ndarray,
    raw: np.ndarray,
    stats_ready: np.ndarray,
    filtered_median: np.ndarray,
    cfg: DetectorConfig,
    grace: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """Values, effective thresholds, condition bits and impact estimates of a cycle.

    `raw` `(..., n, 3)` holds the window requirements; `stats_ready` `(..., n)`
    whether the joint's window had enough finite samples; `grace` (or None) the
    `(own, boost)` masks of `detector.command`, `(..., n)` each: joints in their own
    grace raise no flag (their conditions are still reported), and `boost`
    multiplies the effective thresholds. Every float output is finite: where an
    input was non-finite it is 0 and `fault` says why.
    """
    boost = grace[1] if grace is not None and cfg.grace_scale != 1.0 else None
    out = _identify(cur, prev, raw, stats_ready, filtered_median, cfg, boost)
    if grace is not None:
        out["collision"] = out["collision"] & ~grace[0]
    return out


def _v1(cur: np.ndarray, prev: np.ndarray, cfg: DetectorConfig) -> np.ndarray:
    """Condition 1's value before |·|: ΔPc, or Δ(Pc − Pd) with condition1 = "tracking"."""
    if cfg.condition1 == "tracking":
        return (cur[0] - cur[3]) - (prev[0] - prev[3])
    return cur[0] - prev[0]


def _identify(
    cur: np.ndarray,
    prev: np.ndarray,
    raw: np.ndarray,
    stats_ready: np.ndarray,
    filtered_median: np.ndarray,
    cfg: DetectorConfig,
    boost: np.ndarray | None,
) -> dict[str, np.ndarray]:
    pos, vel, tau, des = cur
    _, pvel, ptau, _ = prev
    if np.isfinite(cur).all() and np.isfinite(prev).all() and stats_ready.all():
        out = _identify_finite(cur, prev, raw, filtered_median, cfg, boost)
        if out is not None:
            return out
    fault = ~np.isfinite(cur).all(axis=0)
    with np.errstate(invalid="ignore", over="ignore"):
        values = np.stack(
            [np.abs(_v1(cur, prev, cfg)), np.abs(pos - des), np.abs(tau - ptau) / cfg.dt],
            axis=-1,
        )
        computable = np.isfinite(values)
        thresholds = _thresholds(raw, cfg, boost)
        thresholds = np.where(stats_ready[..., None], thresholds, 0.0)
        ok = (~fault & stats_ready)[..., None] & computable
        conditions = (values > thresholds) & ok
        out = {
            "values": np.where(computable, values, 0.0),
            "thresholds": thresholds,
            "conditions": conditions,
            "collision": fuse(conditions, cfg.fusion),
            "fault": fault,
            "excess_torque": _finite_or_zero(np.where(stats_ready, tau - filtered_median, 0.0)),
            "displacement": _finite_or_zero(pos - des),
            "velocity_change": _finite_or_zero(vel - pvel),
            "readings": _finite_or_zero(np.stack([tau, pos, vel], axis=-1)),
        }
    return out


def _identify_finite(
    cur: np.ndarray,
    prev: np.ndarray,
    raw: np.ndarray,
    filtered_median: np.ndarray,
    cfg: DetectorConfig,
    boost: np.ndarray | None,
) -> dict[str, np.ndarray] | None:
    """`identify` when every input is finite (the usual cycle): the same results
    from fewer numpy calls; None if a value overflows (the general path handles it)."""
    pos, vel, tau, des = cur
    ppos, pvel, ptau, _ = prev
    values = np.empty((*pos.shape, 3))
    if cfg.condition1 == "tracking":
        values[..., 0] = _v1(cur, prev, cfg)
    else:
        np.subtract(pos, ppos, out=values[..., 0])
    np.subtract(pos, des, out=values[..., 1])
    np.subtract(tau, ptau, out=values[..., 2])
    np.abs(values, out=values)
    values[..., 2] /= cfg.dt
    if not np.isfinite(values[..., 2]).all():
        return None
    thresholds = _thresholds(raw, cfg, boost)
    conditions = values > thresholds
    readings = np.empty((*pos.shape, 3))
    readings[..., 0], readings[..., 1], readings[..., 2] = tau, pos, vel
    return {
        "values": values,
        "thresholds": thresholds,
        "conditions": conditions,
        "collision": fuse(conditions, cfg.fusion),
        "fault": np.zeros(pos.shape, dtype=bool),
        "excess_torque": tau - filtered_median,
        "displacement": pos - des,
        "velocity_change": vel - pvel,
        "readings": readings,
    }
