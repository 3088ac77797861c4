"""Outputs of the detector: one cycle (`StepOutput`) or a whole run (`Series`)."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

__all__ = ["Series", "StepOutput"]


@dataclass(frozen=True)
class StepOutput:
    """One control cycle (spec §4). Per joint, in the detector's column order.

    Units: values/thresholds are (rad, rad, N·m/s); torques N·m; positions rad;
    velocities rad/s. Every float is finite (0 where not ready or faulty).
    """

    ready: bool  # the detector holds a full window (start-up Δt is over)
    values: np.ndarray  # (n, 3) v1 position change, v2 tracking error, v3 torque slope
    thresholds: np.ndarray  # (n, 3) effective thresholds: MAM, dP_max, S_max
    conditions: np.ndarray  # (n, 3) bool, DMC1..3
    collision: np.ndarray  # (n,) bool, FDMC
    fault: np.ndarray  # (n,) bool, a non-finite input this cycle
    outliers: np.ndarray  # (n,) int, torque outliers replaced in the window
    ranges: np.ndarray  # (n, 3) max - min over the window: position, velocity, filtered torque
    excess_torque: np.ndarray  # (n,) Tc[k] - median(T̂)
    displacement: np.ndarray  # (n,) Pc[k] - Pd[k]
    velocity_change: np.ndarray  # (n,) Vc[k] - Vc[k-1]
    filtered_torque: np.ndarray  # (n,) newest sample of the filtered window T̂
    readings: np.ndarray  # (n, 3) (Tc, Pc, Vc) of this cycle (DJC / FDJC)
    joint_ready: np.ndarray  # (n,) bool, the joint's window had >= 3 finite samples
    joint_ids: np.ndarray  # (n,) int, IDs of the columns
    # Momentum residual (detector/residual.py): 0 / False in mode "conditions". `residual`
    # is the observer's external-torque estimate for cycle k - (residual_median - 1) / 2.
    residual: np.ndarray  # (n,) N·m
    residual_flag: np.ndarray  # (n,) bool, |residual| > residual_limit
    # (n,) N·m: this cycle's limit on |residual|, margin · threshold or the adaptive limit
    # below it (spec §8); 0 in mode "conditions".
    residual_limit: np.ndarray

    @property
    def detected_ids(self) -> list[int]:
        """FDJID: IDs of the joints whose final flag is set."""
        return self.joint_ids[self.collision].tolist()

    def condition_ids(self, c: int) -> list[int]:
        """DJID of condition `c` (1, 2 or 3)."""
        if c not in (1, 2, 3):
            raise ValueError(f"condition must be 1, 2 or 3, got {c!r}")
        return self.joint_ids[self.conditions[:, c - 1]].tolist()


@dataclass(frozen=True)
class Series:
    """A whole run: every field of `StepOutput` with a leading cycle axis `T`.

    From the compiled kernel the conditions' fields (all but `ready`, `joint_ids` and the
    residual's three) are views of one buffer, about 150 bytes per joint-sample: keeping one
    of them keeps them all; `.copy()` it to free the rest."""

    ready: np.ndarray  # (T,) bool
    values: np.ndarray  # (T, n, 3)
    thresholds: np.ndarray  # (T, n, 3)
    conditions: np.ndarray  # (T, n, 3) bool
    collision: np.ndarray  # (T, n) bool
    fault: np.ndarray  # (T, n) bool
    outliers: np.ndarray  # (T, n) int
    ranges: np.ndarray  # (T, n, 3)
    excess_torque: np.ndarray  # (T, n)
    displacement: np.ndarray  # (T, n)
    velocity_change: np.ndarray  # (T, n)
    filtered_torque: np.ndarray  # (T, n)
    readings: np.ndarray  # (T, n, 3)
    joint_ready: np.ndarray  # (T, n) bool
    joint_ids: np.ndarray  # (n,) int
    residual: np.ndarray  # (T, n) N·m
    residual_flag: np.ndarray  # (T, n) bool
    residual_limit: np.ndarray  # (T, n) N·m

    def __len__(self) -> int:
        return len(self.ready)

    def __getitem__(self, k: int) -> StepOutput:
        """Cycle `k` as a `StepOutput`."""
        kw = {f.name: getattr(self, f.name)[k] for f in fields(self) if f.name != "joint_ids"}
        kw["ready"] = bool(kw["ready"])
        return StepOutput(joint_ids=self.joint_ids, **kw)


def empty_arrays(shape: tuple[int, ...]) -> dict[str, np.ndarray]:
    """Zero outputs (not ready) for leading `shape` = (..., n)."""
    z = np.zeros
    return {
        "values": z((*shape, 3)),
        "thresholds": z((*shape, 3)),
        "conditions": z((*shape, 3), dtype=bool),
        "collision": z(shape, dtype=bool),
        "fault": z(shape, dtype=bool),
        "outliers": z(shape, dtype=np.int64),
        "ranges": z((*shape, 3)),
        "excess_torque": z(shape),
        "displacement": z(shape),
        "velocity_change": z(shape),
        "filtered_torque": z(shape),
        "readings": z((*shape, 3)),
        "joint_ready": z(shape, dtype=bool),
        "residual": z(shape),
        "residual_flag": z(shape, dtype=bool),
        "residual_limit": z(shape),
    }
