"""The Execution layer: which joints hold after an unplanned collision (shared spec §5).

Policies:

- `monitor`: report only, nothing holds.
- `hold`: every joint of the affected kinematic chain (right arm, left arm,
  right leg, left leg, head, torso) holds its position until `hold_time` s
  after the chain's last unplanned flag.
- `retract`: as `hold`, but the held joints first back off along the path they were
  commanded along (the simulator's `retract`; a source without it just holds): for
  clamping, where holding in place keeps pressing (docs/obstacles.md).
- `stop`: every joint holds and the stop latches until an operator clears it,
  like an industrial protective stop. While latched, the session refuses motions
  and joint targets; clearing it releases the holds into the pose they held (the
  session makes that pose the robot's goal), never back into the old motion.

`Reaction.status()` says what holds and why: the stop's time and the joints
whose flags latched it, and per held chain since when and which joints flagged.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.settings import POLICIES

__all__ = ["CHAINS", "Reaction", "ReactionChange", "StopCause", "chain_of"]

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


@dataclass(frozen=True)
class StopCause:
    """Why a protective stop latched: session time `t` (s) of the first unplanned flag
    and the names of the joints flagged in that cycle."""

    t: float
    joints: tuple[str, ...]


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
        self._chain_since = np.full(len(self._chains), np.nan)  # s, when each hold began
        self._chain_joints: list[tuple[str, ...]] = [()] * len(self._chains)  # who flagged
        self.hold_time = float(hold_time)
        self.latched = False
        self.stop_cause: StopCause | None = None  # the latched stop's cause (None when clear)
        self.last_cleared: float | None = None  # session time (s) of the last stop clear
        self.policy = "hold"
        self.set_policy(policy)

    @property
    def chains(self) -> dict[str, tuple[str, ...]]:
        """Chain name → joint names on it."""
        return {c: tuple(self._names[m]) for c, m in zip(self._chains, self._membership)}

    @property
    def chains_held(self) -> bool:
        """Some chain is held now (a hold, or everything under a latched stop)."""
        return bool(self._held_chains.any())

    @property
    def held(self) -> np.ndarray:
        """`(n,)` bool: joints being held now (read-only view)."""
        return self._held

    def set_policy(self, policy: str) -> None:
        if policy not in POLICIES:
            raise ValueError(f"policy: {policy!r} is not one of {', '.join(POLICIES)}")
        self.policy = policy

    def clear_stop(self, t: float | None = None) -> None:
        """Unlatch a protective stop at session time `t`; the held joints are released
        at the next update (the caller decides what they then track)."""
        if self.latched:
            self.last_cleared = t
        self.latched = False
        self.stop_cause = None

    def release_holds(self) -> None:
        """Drop every chain hold at once (a latched stop stays): a replay's seek or wrap,
        after which the holds of another pass of the recording mean nothing."""
        if self.latched:
            return
        self._held_chains = np.zeros_like(self._held_chains)
        self._held = np.zeros_like(self._held)
        self._last_flag[:] = -np.inf
        self._chain_since[:] = np.nan
        self._chain_joints = [()] * len(self._chains)

    def status(self) -> dict[str, object]:
        """JSON-able: `latched`, `stop` ({t, joints} or None), `held` (joint names),
        `chains` (held chain → {since, joints flagged}), `last_cleared` (s or None)."""
        cause = self.stop_cause
        chains = {
            c: {"since": float(self._chain_since[i]), "flagged": list(self._chain_joints[i])}
            for i, c in enumerate(self._chains)
            if self._held_chains[i]
        }
        return {
            "policy": self.policy,
            "latched": self.latched,
            "stop": None if cause is None else {"t": cause.t, "joints": list(cause.joints)},
            "held": [str(n) for n in self._names[self._held]],
            "chains": chains,
            "last_cleared": self.last_cleared,
        }

    def update(self, t: float, flags: np.ndarray) -> ReactionChange:
        """One cycle: `flags` `(n,)` bool, the unplanned final collision flags at time `t` (s)."""
        if flags.any():
            hit = (self._membership & flags).any(axis=1)
            self._last_flag[hit] = t
            if self.policy == "stop" and not self.latched:
                self.latched = True
                self.stop_cause = StopCause(float(t), tuple(str(n) for n in self._names[flags]))
        if self.latched:
            want = np.ones_like(self._held_chains)
        elif self.policy in ("hold", "retract"):
            want = (t - self._last_flag) < self.hold_time
        else:
            want = np.zeros_like(self._held_chains)
        if np.array_equal(want, self._held_chains):
            return _NO_CHANGE
        new = want & ~self._held_chains
        start = self._membership[new].any(axis=0)
        stop = self._membership[self._held_chains & ~want].any(axis=0)
        self._chain_since[new] = t
        self._chain_since[~want] = np.nan
        for i in np.flatnonzero(new):  # a few chains at most, only when a hold starts
            on = self._membership[i] & flags
            self._chain_joints[i] = tuple(str(n) for n in self._names[on])
        self._held_chains = want
        self._held = np.any(self._membership[want], axis=0)
        return ReactionChange(hold=tuple(self._names[start]), resume=tuple(self._names[stop]))
