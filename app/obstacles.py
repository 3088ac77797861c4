"""The session's side of obstacles: typed input at the edge, the obstacle and contact
snapshots other threads read, and matching contacts to the detector's events.

`ObstacleBook` is owned by the loop thread; its `obstacles` and `contacts` tuples are
replaced, never mutated, so the API and the view read them without a lock. A contact is
matched to the earliest event with a flag, on a joint that moves the contact's link, at
most one control cycle before its first touch and at most `match_window` s after it (as
hits are matched, app/events.py); the event then carries the contact's `contact_id` and
the contact the event's `event_id`, the flag time `t_flag`, the reaction latency
`reaction_latency` (s, `t_reaction − t_flag`; 0 means the hold took effect at the next physics
step after the flagged cycle) and `peak_after_flag_share` (what an instant reaction at the
flag would have saved at best).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from app.errors import InvalidInput
from app.validate import field_of
from sim import robot
from sim.contacts import ContactRecord
from sim.obstacles import ObstaclePose, ObstacleSpec

__all__ = ["ObstacleBook", "ObstacleNotFound", "obstacle_pose", "obstacle_spec"]


class ObstacleNotFound(InvalidInput):
    """No obstacle with this id (HTTP 404)."""


_FIELDS = ("shape", "size", "position", "quat", "mount", "region")


def obstacle_spec(fields: Mapping[str, Any]) -> ObstacleSpec:
    """An `ObstacleSpec` from JSON-like fields; `InvalidInput` naming the bad field."""
    known = set(_FIELDS)
    extra = sorted(set(fields) - known)
    if extra:
        raise InvalidInput(extra[0], f"unknown field; fields: {', '.join(sorted(known))}")
    for name in ("shape", "size", "position"):
        if name not in fields:
            raise InvalidInput(name, "is required")
    try:
        return ObstacleSpec(**dict(fields))
    except ValueError as e:
        raise InvalidInput(field_of(str(e), _FIELDS, "obstacle"), str(e)) from None


def obstacle_pose(position: Any, quat: Any = None) -> ObstaclePose:
    """An `ObstaclePose`; `InvalidInput` naming the bad field."""
    try:
        return ObstaclePose(position, (1.0, 0.0, 0.0, 0.0) if quat is None else quat)
    except ValueError as e:
        raise InvalidInput(field_of(str(e), _FIELDS, "position"), str(e)) from None


def _chain_joint_ids(link: str) -> frozenset[int]:
    ids = [robot.joint_by_link(x) for x in robot.chain_links(link)]
    return frozenset(j.id for j in ids if j is not None)


class ObstacleBook:
    """Snapshots of obstacles and contacts (loop thread writes, any thread reads)."""

    def __init__(self, dt: float, match_window: float) -> None:
        self.dt, self.match_window = float(dt), float(match_window)
        self.obstacles: tuple[dict[str, Any], ...] = ()
        self.contacts: tuple[dict[str, Any], ...] = ()
        self._done: dict[int, dict[str, Any]] = {}  # finished, matched contacts: final
        self._chains: dict[str, frozenset[int]] = {}
        self._event_of: dict[int, int] = {}  # event_id → contact_id
        self._recent: tuple[dict[str, Any], ...] = ()

    def refresh(
        self,
        obstacles: Sequence[dict[str, Any]],
        records: Sequence[ContactRecord],
        events: Sequence[Mapping[str, Any]],
        t: float,
    ) -> bool:
        """New snapshots at session time `t` (s); True when the contacts changed."""
        self.obstacles = tuple(obstacles)
        out = []
        for rec in records:
            d = self._done.get(rec.contact_id)
            if d is None:
                d = self._contact_dict(rec, events)
                # Final once ended and either matched or past the matching window.
                if rec.t_end is not None and (
                    d["event_id"] is not None or t > rec.t_contact + self.match_window + 0.5
                ):
                    self._done[rec.contact_id] = d
            out.append(d)
        if len(self._done) > 2 * len(records) + 16:
            keep = {r.contact_id for r in records}
            self._done = {k: v for k, v in self._done.items() if k in keep}
        changed = tuple(out) != self.contacts
        self.contacts = tuple(out)
        # The few that can still be recent: the stream filters these each cycle.
        self._recent = tuple(c for c in out if c["t_end"] is None or c["t_end"] >= t - 1.0)
        return changed

    def _contact_dict(self, rec: ContactRecord, events: Sequence[Mapping[str, Any]]) -> dict:
        d = rec.to_dict()
        chain = self._chains.get(rec.link)
        if chain is None:
            chain = self._chains[rec.link] = _chain_joint_ids(rec.link)
        lo, hi = rec.t_contact - self.dt, rec.t_contact + self.match_window
        event_id, t_flag = None, None
        for ev in events:
            if ev.get("planned"):
                continue
            times = [j["t_first"] for j in ev.get("joints", ()) if j.get("id") in chain]
            times = [x for x in times if lo <= x <= hi]
            if times and (t_flag is None or min(times) < t_flag):
                event_id, t_flag = ev["event_id"], min(times)
        d["event_id"], d["t_flag"] = event_id, t_flag
        d["detection_latency"] = None if t_flag is None else round(t_flag - rec.t_contact, 9)
        lat = None
        if t_flag is not None and rec.t_reaction is not None:
            lat = rec.t_reaction - t_flag
        d["reaction_latency"] = lat
        d["reaction_latency_cycles"] = None if lat is None else round(lat / self.dt)
        d["peak_after_flag_share"] = rec.after_flag_share(t_flag)
        if event_id is not None:
            self._event_of[event_id] = rec.contact_id
        return d

    def recent(self, t: float, keep: float = 0.5) -> tuple[dict[str, Any], ...]:
        """Contacts in progress or ended within `keep` s of session time `t` (the stream's)."""
        lo = t - keep
        return tuple(c for c in self._recent if c["t_end"] is None or c["t_end"] >= lo)

    def annotate_events(self, events: tuple[dict[str, Any], ...]) -> tuple[dict[str, Any], ...]:
        """`events` with `contact_id` (None or the matched contact's) on every event."""
        if not self._event_of:
            return events
        out = []
        for e in events:
            cid = self._event_of.get(e["event_id"])
            out.append(e if e.get("contact_id") == cid else {**e, "contact_id": cid})
        return tuple(out)
