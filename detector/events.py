"""Collision events: per-cycle flags turned into what an operator reads (spec §5).

An event opens when a joint's final flag rises while no event is open. While
it is open it collects every joint that is flagged, with the time it was first
flagged and its condition bits at that moment. It closes once no joint has
been flagged for `quiet` seconds; its `t_end` is the last flagged time. An
event is *planned* when each of its joints was first flagged inside a declared
expected contact for that joint (joints and time); planned events are
reported, and the application does not react to them.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["CollisionEvent", "EventConfig", "EventJoint", "EventTracker", "PlannedContact"]


@dataclass(frozen=True)
class EventConfig:
    """Settings of the event tracker.

    Attributes:
        quiet: s without any flag after which an open event closes.
        max_events: closed events kept (oldest dropped first).
    """

    quiet: float = 0.3
    max_events: int = 1000

    def __post_init__(self) -> None:
        if (
            not (isinstance(self.quiet, int | float) and math.isfinite(self.quiet))
            or self.quiet < 0
        ):
            raise ValueError(f"quiet must be a finite number of seconds >= 0, got {self.quiet!r}")
        if isinstance(self.max_events, bool) or not isinstance(self.max_events, int):
            raise ValueError(f"max_events must be an integer, got {self.max_events!r}")
        if self.max_events < 1:
            raise ValueError(f"max_events must be >= 1, got {self.max_events}")


@dataclass(frozen=True)
class PlannedContact:
    """Expected contact on `joint_ids` during `[t_start, t_end]` (s)."""

    joint_ids: frozenset[int]
    t_start: float
    t_end: float

    def covers(self, joint_id: int, t: float) -> bool:
        return joint_id in self.joint_ids and self.t_start <= t <= self.t_end


@dataclass
class EventJoint:
    """A joint of an event: when it was first flagged and why (`conditions`: the paper's
    three at that cycle; `residual`: the momentum residual's flag then)."""

    id: int
    t_first: float
    conditions: tuple[bool, bool, bool]
    planned: bool
    residual: bool = False

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "t_first": self.t_first,
            "conditions": list(self.conditions),
            "residual": self.residual,
            "planned": self.planned,
        }


@dataclass
class CollisionEvent:
    """One collision: the joints that felt it, in the order they were flagged."""

    event_id: int
    t_start: float
    t_last: float
    joints: list[EventJoint] = field(default_factory=list)
    t_end: float | None = None  # None while open
    hit_id: int | None = None  # set by whoever knows the hits (the application)

    @property
    def open(self) -> bool:
        return self.t_end is None

    @property
    def planned(self) -> bool:
        return bool(self.joints) and all(j.planned for j in self.joints)

    @property
    def joint_ids(self) -> list[int]:
        return [j.id for j in self.joints]

    def to_dict(self) -> dict[str, Any]:
        """The `GET /api/events` object."""
        return {
            "event_id": self.event_id,
            "t_start": self.t_start,
            "t_end": self.t_end,
            "open": self.open,
            "planned": self.planned,
            "hit_id": self.hit_id,
            "joints": [j.to_dict() for j in self.joints],
        }


class EventTracker:
    """Turns per-cycle final flags into `CollisionEvent`s.

    `joint_ids` are the IDs of the detector's columns, in order.
    """

    def __init__(self, cfg: EventConfig | None = None, joint_ids: Sequence[int] = ()) -> None:
        self.cfg = cfg if cfg is not None else EventConfig()
        self._ids = np.asarray(list(joint_ids), dtype=np.int64)
        if self._ids.ndim != 1 or len(set(self._ids.tolist())) != len(self._ids):
            raise ValueError("joint_ids must be a sequence of unique integers")
        self._events: deque[CollisionEvent] = deque(maxlen=self.cfg.max_events)
        self._open: CollisionEvent | None = None
        self._seen = np.zeros(len(self._ids), dtype=bool)
        self._planned: list[PlannedContact] = []
        self._next_id = 1

    @property
    def events(self) -> list[CollisionEvent]:
        """All kept events, oldest first (the open one last)."""
        return list(self._events)

    @property
    def open_event(self) -> CollisionEvent | None:
        return self._open

    @property
    def planned_contacts(self) -> list[PlannedContact]:
        return list(self._planned)

    def since(self, t: float) -> list[CollisionEvent]:
        """Events still open or that ended at or after `t`."""
        return [e for e in self._events if e.t_end is None or e.t_end >= t]

    def declare_planned(
        self, joint_ids: Iterable[int], t_start: float, t_end: float
    ) -> PlannedContact:
        """Declare expected contact on `joint_ids` during `[t_start, t_end]`."""
        ids = frozenset(int(i) for i in joint_ids)
        unknown = ids - set(self._ids.tolist())
        if not ids:
            raise ValueError("joints must name at least one joint ID")
        if unknown:
            raise ValueError(f"unknown joint ID(s): {sorted(unknown)}")
        if not (math.isfinite(t_start) and math.isfinite(t_end)) or t_end < t_start:
            raise ValueError(f"planned contact needs t_start <= t_end, got {t_start}, {t_end}")
        contact = PlannedContact(ids, float(t_start), float(t_end))
        self._planned.append(contact)
        return contact

    def planned_mask(self, t: float) -> np.ndarray:
        """(n,) bool: joints inside a declared expected contact at time `t`."""
        mask = np.zeros(len(self._ids), dtype=bool)
        for c in self._planned:
            if c.t_start <= t <= c.t_end:
                mask |= np.isin(self._ids, list(c.joint_ids))
        return mask

    def update(
        self,
        t: float,
        collision: np.ndarray,
        conditions: np.ndarray,
        residual: np.ndarray | None = None,
    ) -> list[CollisionEvent]:
        """Feed one cycle at time `t` (s): `collision` (n,), `conditions` (n, 3), the
        residual's flags `residual` (n,) (None: no residual).

        Returns the events that opened or closed in this cycle (usually none).
        """
        changed: list[CollisionEvent] = []
        if not collision.any():
            ev = self._open
            if ev is not None and t - ev.t_last >= self.cfg.quiet:
                ev.t_end = ev.t_last
                self._open = None
                changed.append(ev)
                self._prune(t)
            return changed
        ev = self._open
        if ev is None:
            ev = CollisionEvent(event_id=self._next_id, t_start=t, t_last=t)
            self._next_id += 1
            self._open = ev
            self._seen[:] = False
            self._events.append(ev)
            changed.append(ev)
        ev.t_last = t
        new = collision & ~self._seen
        if new.any():
            self._seen |= new
            for col in np.flatnonzero(new):  # only joints newly flagged: rare, not every cycle
                jid = int(self._ids[col])
                planned = any(c.covers(jid, t) for c in self._planned)
                bits = tuple(bool(b) for b in conditions[col])
                by_r = residual is not None and bool(residual[col])
                ev.joints.append(EventJoint(jid, t, bits, planned, by_r))  # type: ignore[arg-type]
        return changed

    def _prune(self, t: float) -> None:
        self._planned = [c for c in self._planned if c.t_end >= t - self.cfg.quiet]
