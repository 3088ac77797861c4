"""Link colours from the detector state (vectorised over links)."""

from __future__ import annotations

from typing import Literal

import numpy as np

LinkState = Literal["normal", "held", "condition", "planned", "planned_hit", "collision", "fault"]

# Index order of the state codes below; higher code wins where several apply.
STATES: tuple[LinkState, ...] = (
    "normal",
    "held",
    "condition",
    "planned",
    "planned_hit",
    "collision",
    "fault",
)
PALETTE: dict[LinkState, tuple[int, int, int]] = {
    "normal": (175, 182, 194),
    "held": (236, 168, 176),  # a red tint: the reaction holds this chain
    "condition": (245, 170, 40),
    "planned": (120, 200, 215),  # declared expected contact: pale teal, never red
    "planned_hit": (0, 150, 170),  # a flag inside a declared contact: deep teal
    "collision": (220, 0, 0),
    "fault": (200, 40, 220),
}
#: s a joint's conditions must stay violated, every cycle, before its link turns orange:
#: an on-delay, as alarm practice (ISA-18.2) handles chattering alarms. Single torque-rate
#: violations come and go at rest (0.6 % of a joint's cycles: some link in 16 % of them,
#: shipped settings, idle), an impact's last tens of ms.
ATTENTION_DELAY = 0.024
#: What each colour means, for the always-visible legend (same order as STATES).
MEANING: dict[LinkState, str] = {
    "normal": "normal",
    "held": "held by the reaction (stop or hold)",
    "condition": f"a condition (C1-C3) violated ≥ {ATTENTION_DELAY * 1000:.0f} ms",
    "planned": "planned contact declared",
    "planned_hit": "planned contact felt",
    "collision": "unplanned collision",
    "fault": "sensor fault (non-finite input)",
}
MALLET_COLOR = (120, 80, 40)


class Attention:
    """Per joint, whether some condition has been violated on each of the last
    `ATTENTION_DELAY` s of cycles (`dt` s each): what the view colours orange. Fed every
    cycle by the loop, since the view itself sees only one cycle in several."""

    def __init__(self, n: int, dt: float, delay: float = ATTENTION_DELAY) -> None:
        self.cycles = max(1, round(delay / dt))
        self._run = np.zeros(n, dtype=np.int64)

    def update(self, conditions: np.ndarray) -> np.ndarray:
        """`(n,)` bool from this cycle's `(n, 3)` conditions."""
        violated = np.asarray(conditions, bool).any(axis=1)
        self._run = np.where(violated, self._run + 1, 0)
        return self._run >= self.cycles

    def reset(self) -> None:
        self._run[:] = 0


IMPACT_COLOR = (255, 120, 0)


class LinkColorer:
    """Turns per-joint flags into a state code per link, holding collisions.

    `joint_link` maps each joint (detector column order) to its link index
    in `0..n_links-1`. A link that collided keeps the collision state for
    `hold` seconds of the caller's clock after its last collided cycle.
    """

    def __init__(self, joint_link: np.ndarray, n_links: int, hold: float) -> None:
        self._joint_link = np.asarray(joint_link, dtype=int)
        self._n = n_links
        self._hold = hold
        self._last_hit = np.full(n_links, -np.inf)
        self._last_note = -np.inf
        self._sticky = False

    @property
    def sticky(self) -> bool:
        """Keep the marks of the latest collision until `reset` (the operator's choice).
        Turning it on starts clean; a collision more than `BURST_GAP` s after the last
        mark replaces the kept marks, so they are always those of the hit at hand."""
        return self._sticky

    @sticky.setter
    def sticky(self, on: bool) -> None:
        if on and not self._sticky:
            self.reset()
        self._sticky = bool(on)

    BURST_GAP = 1.0  # s without a new mark after which a new collision is a new one

    def note(self, now: float, joints: np.ndarray) -> None:
        """Mark links of the joints in `joints` ((n,) bool, or column indices)
        as collided at time `now`."""
        idx = np.asarray(joints)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)
        if idx.size:
            if self._sticky and now - self._last_note > self.BURST_GAP:
                self._last_hit[:] = -np.inf  # a new collision: drop the previous one's marks
            self._last_note = now
            self._last_hit[self._joint_link[idx]] = now

    def states(
        self,
        now: float,
        attention: np.ndarray,
        collision: np.ndarray,
        planned: np.ndarray,
        fault: np.ndarray,
        held: np.ndarray | None = None,
    ) -> np.ndarray:
        """(n_links,) int codes into `STATES` for per-joint (n,) flags of the newest
        cycle (`attention`: conditions violated long enough, `Attention`; `held`: joints
        the reaction holds), plus collisions `note`d within the last `hold` s."""
        jl = self._joint_link
        code = np.zeros(self._n, dtype=int)
        collision, planned = np.asarray(collision, bool), np.asarray(planned, bool)
        self.note(now, collision & ~planned)
        recent = (now - self._last_hit) <= self._hold
        if self.sticky:
            recent |= np.isfinite(self._last_hit)
        # np.maximum.at: several joints may move the same link.
        if held is not None:
            np.maximum.at(code, jl, np.where(np.asarray(held, bool), 1, 0))
        np.maximum.at(code, jl, np.where(np.asarray(attention, bool), 2, 0))
        np.maximum.at(code, jl, np.where(planned, np.where(collision, 4, 3), 0))
        code[recent] = np.maximum(code[recent], 5)
        np.maximum.at(code, jl, np.where(np.asarray(fault, bool), 6, 0))
        return code

    def reset(self) -> None:
        self._last_hit[:] = -np.inf
        self._last_note = -np.inf


def color_of(code: int) -> tuple[int, int, int]:
    return PALETTE[STATES[code]]


def hex_of(state: LinkState) -> str:
    r, g, b = PALETTE[state]
    return f"#{r:02x}{g:02x}{b:02x}"


class EventWatcher:
    """Finds joints newly listed in collision events since the last call, so a
    flag shorter than the gap between two sampled frames still marks its link."""

    def __init__(self, joint_ids: list[int]) -> None:
        self._col = {jid: i for i, jid in enumerate(joint_ids)}
        self._seen: dict[object, set[int]] = {}

    def new_joints(self, events) -> list[int]:
        """Column indices of joints that joined an unplanned event since the last call
        (not those inside a declared contact)."""
        out: list[int] = []
        for ev in list(events)[-20:]:  # newest last: older ones are closed
            seen = self._seen.setdefault(ev.get("event_id"), set())
            new = [j for j in ev.get("joints", ()) if j.get("id") not in seen]
            if not new:
                continue
            seen |= {j.get("id") for j in new}
            if not ev.get("planned"):
                # A joint inside a declared contact stays teal in an event that other,
                # unplanned joints make unplanned (its own `planned` says so).
                ids = [j.get("id") for j in new if not j.get("planned")]
                out += [self._col[i] for i in ids if i in self._col]
        if len(self._seen) > 1000:  # forget the oldest (dicts keep insertion order)
            for k in list(self._seen)[:500]:
                del self._seen[k]
        return out
