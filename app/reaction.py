"""The Execution layer: which joints hold after an unplanned collision (shared spec §5).

Policies:

- `monitor`: report only, nothing holds.
- `hold`: every joint of the affected kinematic chain (right arm, left arm,
  right leg, left leg, head, torso) holds its position until `hold_time` s
  after the chain's last unplanned flag.
- `stop`: every joint holds and the stop latches until an operator clears it,
  like an industrial protective stop.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.settings import POLICIES

__all__ = ["CHAINS", "Reaction", "ReactionChange", "chain_of"]

CHAINS: tuple[str, ...] = ("right_arm", "left_arm", "right_leg", "left_leg", "head", "torso")
_PREFIXES = {
    "r_arm_": "right_arm",
    "l_arm_": "left_arm",
    "r_leg_": "right_leg",
    "l_leg_": "left_leg",
    "head_": "head",
    "torso_": "torso",
}


def chain_of(name: str) -> str:
    """The kinematic chain of a joint (or link) by its THORMANG3 name."""
    for prefix, chain in _PREFIXES.items():
        if name.startswith(prefix):
            return chain
    raise ValueError(f"joint {name!r}: belongs to no known chain ({', '.join(CHAINS)})")


@dataclass(frozen=True)
class ReactionChange:
    """Joints to start holding and joints to release this cycle (names)."""

    hold: tuple[str, ...] = ()
    resume: tuple[str, ...] = ()


_NO_CHANGE = ReactionChange()


class Reaction:
    """Turns each cycle's unplanned collision flags `(n,)` into hold/resume decisions."""

    def __init__(self, joint_names: Sequence[str], policy: str, hold_time: float) -> None:
        self._names = np.array(joint_names, dtype=object)
        chains = [chain_of(n) for n in joint_names]
        self._chains = tuple(c for c in CHAINS if c in chains)
        # membership[c, j]: joint j is on chain c
        self._membership = np.array([[c == cj for cj in chains] for c in self._chains], dtype=bool)
        self._last_flag = np.full(len(self._chains), -np.inf)
        self._held_chains = np.zeros(len(self._chains), dtype=bool)
        self._held = np.zeros(len(joint_names), dtype=bool)
        self.hold_time = float(hold_time)
        self.latched = False
        self.policy = "hold"
        self.set_policy(policy)

    @property
    def chains(self) -> dict[str, tuple[str, ...]]:
        """Chain name → joint names on it."""
        return {c: tuple(self._names[m]) for c, m in zip(self._chains, self._membership)}

    @property
    def held(self) -> np.ndarray:
        """`(n,)` bool: joints being held now (read-only view)."""
        return self._held

    def set_policy(self, policy: str) -> None:
        if policy not in POLICIES:
            raise ValueError(f"policy: {policy!r} is not one of {', '.join(POLICIES)}")
        self.policy = policy

    def clear_stop(self) -> None:
        """Unlatch a protective stop; the held joints are released at the next update."""
        self.latched = False

    def update(self, t: float, flags: np.ndarray) -> ReactionChange:
        """One cycle: `flags` `(n,)` bool, the unplanned final collision flags at time `t` (s)."""
        if flags.any():
            hit = (self._membership & flags).any(axis=1)
            self._last_flag[hit] = t
            if self.policy == "stop":
                self.latched = True
        if self.latched:
            want = np.ones_like(self._held_chains)
        elif self.policy == "hold":
            want = (t - self._last_flag) < self.hold_time
        else:
            want = np.zeros_like(self._held_chains)
        if np.array_equal(want, self._held_chains):
            return _NO_CHANGE
        start = self._membership[want & ~self._held_chains].any(axis=0)
        stop = self._membership[self._held_chains & ~want].any(axis=0)
        self._held_chains = want
        self._held = self._membership[want].any(axis=0)
        return ReactionChange(hold=tuple(self._names[start]), resume=tuple(self._names[stop]))
