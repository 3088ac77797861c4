"""Collision events of the session: the detector's `EventTracker` plus matching to known hits.

An event is matched to the latest hit whose first contact `t_contact` lies at
most one control cycle after the event's start or one of its joints' first
flags, and at most `match_window` s before it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from detector import StepOutput

__all__ = ["EventLog"]

_MATCH_MARGIN = 0.5  # s: a hit's ground truth reaches the session within this after contact


class EventLog:
    """Owned by the loop thread; `snapshot` (immutable) is what other threads read."""

    def __init__(
        self,
        joint_ids: Sequence[int],
        options: Mapping[str, Any],
        match_window: float,
        dt: float,
    ) -> None:
        from detector import EventConfig, EventTracker

        try:
            cfg = EventConfig(**options)
        except TypeError as e:
            raise ValueError(f"events settings: {e}") from None
        self._tracker = EventTracker(cfg, joint_ids=list(joint_ids))
        self._match_window = float(match_window)
        self._dt = float(dt)
        self._closed: dict[int, dict[str, Any]] = {}  # event_id → its (final) dict
        self._open: dict[int, Any] = {}
        self.snapshot: tuple[dict[str, Any], ...] = ()

    @property
    def any_open(self) -> bool:
        return bool(self._open)

    def update(self, t: float, out: StepOutput) -> bool:
        """Feed one cycle's detector output; True when an event opened or closed."""
        changes = self._tracker.update(t, out.collision, out.conditions, out.residual_flag)
        for ev in changes:
            if ev.t_end is None:
                self._open[ev.event_id] = ev
            else:
                self._open.pop(ev.event_id, None)
        return bool(changes)

    def declare_planned(self, joint_ids: Sequence[int], t_start: float, t_end: float) -> None:
        self._tracker.declare_planned(list(joint_ids), t_start, t_end)

    def refresh(self, t: float, hits: Sequence[Mapping[str, Any]]) -> None:
        """Rebuild `snapshot` at session time `t`, matching recent events to `hits`."""
        contacts = sorted(
            (h["t_contact"], h["hit_id"]) for h in hits if h.get("t_contact") is not None
        )
        events = self._tracker.events
        # Only events flagged recently can still meet a hit whose contact was just learnt.
        horizon = t - self._match_window - _MATCH_MARGIN
        if contacts:
            for ev in reversed(events):
                if ev.t_last < horizon:
                    break
                if ev.hit_id is None:
                    hid = self._match(ev, contacts)
                    if hid is not None:
                        ev.hit_id = hid
                        self._closed.pop(ev.event_id, None)
        out = []
        for ev in events:
            d = self._closed.get(ev.event_id)
            if d is None:
                d = ev.to_dict()  # plain floats, bools and lists already
                if not ev.open:  # closed events only change by being matched (above)
                    self._closed[ev.event_id] = d
            out.append(d)
        if len(self._closed) > 2 * len(events):  # the tracker dropped old events
            keep = {ev.event_id for ev in events}
            self._closed = {k: v for k, v in self._closed.items() if k in keep}
        self.snapshot = tuple(out)

    def _match(self, ev: Any, contacts: list[tuple[float, int]]) -> int | None:
        times = [ev.t_start, *(j.t_first for j in ev.joints)]
        best = None
        for t_contact, hid in contacts:
            lo, hi = t_contact - self._dt, t_contact + self._match_window
            if any(lo <= t <= hi for t in times):
                best = hid  # contacts are sorted: the latest matching hit wins
        return best
