"""Collision events of the session: the detector's `EventTracker` plus matching to known hits.

An event is matched to the latest hit whose first contact `t_contact` lies at
most one control cycle after the event's start, and at most `match_window` s before
it; failing that, the same for one of its joints' first flags.
"""

from __future__ import annotations

import bisect
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from detector import StepOutput

__all__ = ["EventLog"]

_MATCH_MARGIN = 0.5  # s: a hit's ground truth reaches the session within this after contact
_COVER_LOOKBACK = 16  # events that opened before a contact and may still be open at it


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
        #: Session time at which a hit's outcome becomes final (`outcomes`), inf: none.
        self.outcome_due = float("inf")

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
                # Matched again while recent: an event that opened before the newest hit's
                # contact reached the session was matched to an older hit on that link.
                hid = self._match(ev, contacts)
                if hid is not None and hid != ev.hit_id:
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

    def outcomes(self, t: float, hits: Sequence[dict[str, Any]]) -> tuple[dict[str, Any], ...]:
        """`hits` (as `refresh` saw them) with `event_id`, the first event matched to the
        hit (else the first one open at its contact: hits in quick succession share one
        event) or None, and `flagged`: True once there is such an event; False once its
        matching window has passed without one (a hit no joint flagged: e.g. a frontal
        chest hit on the mounted robot, which loads no joint); None before that, or
        without contact. A hit whose outcome is unchanged is passed on as it came."""
        first: dict[Any, Any] = {}
        for ev in self.snapshot:  # oldest first
            hid = ev.get("hit_id")
            if hid is not None and hid not in first:
                first[hid] = ev.get("event_id")
        out: list[dict[str, Any]] = []
        due = float("inf")
        final = self._match_window + _MATCH_MARGIN
        # Events older than the log's oldest were dropped by the tracker (a replay's
        # recorded outcomes, of other settings, name events that are not dropped).
        oldest = self.snapshot[0].get("event_id") if self.snapshot else None
        events: list[Any] = []  # the tracker's, in the order they opened: built once needed
        starts: list[float] = []
        for h in hits:
            eid = first.get(h.get("hit_id"))
            tc = h.get("t_contact")
            if eid is None and tc is not None:
                if not events:
                    events = self._tracker.events
                    starts = [ev.t_start for ev in events]
                cover = self._covering(events, starts, float(tc))
                eid = None if cover is None else cover.event_id
            prev = h.get("event_id")
            dropped = oldest is not None and prev is not None and prev < oldest
            if eid is not None:
                flagged: bool | None = True
            elif h.get("flagged") is True and dropped:  # its event has left the log
                out.append(h)
                continue
            elif tc is not None and t >= float(tc) + final:
                flagged = False
            else:
                flagged = None
                if tc is not None:
                    due = min(due, float(tc) + final)
            if "flagged" not in h or h.get("flagged") != flagged or h.get("event_id") != eid:
                h = {**h, "event_id": eid, "flagged": flagged}
            out.append(h)
        self.outcome_due = due
        return tuple(out)

    def _match(self, ev: Any, contacts: list[tuple[float, int]]) -> int | None:
        """The latest hit that can have started `ev`; else (an event already open before
        the hit that explains its later joints) the latest that matches a joint's first
        flag. Without the preference, hits in quick succession during one long event
        took it from the hit that opened it."""
        for times in ([ev.t_start], [j.t_first for j in ev.joints]):
            best = None
            for t_contact, hid in contacts:
                lo, hi = t_contact - self._dt, t_contact + self._match_window
                if any(lo <= t <= hi for t in times):
                    best = hid  # contacts are sorted: the latest matching hit wins
            if best is not None:
                return best
        return None

    def _covering(self, events: Sequence[Any], starts: list[float], t_contact: float) -> Any:
        """The earliest of the events that opened last before `t_contact` (`starts`: their
        `t_start`, in order) still open at it: a hit that lands while an event another hit
        opened is open is felt by joints already flagged (it cannot open an event of its
        own). Any open event counts: which joints a hit loads is not known here. Looks
        back over at most `_COVER_LOOKBACK` events: the loop calls this for every hit."""
        found = None
        last = bisect.bisect_right(starts, t_contact) - 1
        for i in range(last, max(-1, last - _COVER_LOOKBACK), -1):
            ev = events[i]
            if ev.t_end is None or ev.t_end >= t_contact:
                found = ev
        return found
