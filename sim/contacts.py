"""Ground truth of every contact between the robot and an obstacle, from MuJoCo's contacts.

Every physics step while an obstacle is in the scene, the normal forces of the contacts
between an obstacle's geom and a robot link (`mj_contactForce`) are summed per (obstacle,
link) pair. One `ContactRecord` is one episode of such a pair: it starts at the first step
with force and ends `GAP` s after the last (a bounce within that gap is the same contact).

A record keeps the peak force and when it came, the impulse (force integrated over time,
N·s), the largest elastic energy stored in the region (½ k δ², J, δ the compression of the
obstacle's spring), the approach speed of the link's contact point along the contact normal
at first touch (m/s), the time the reaction started (`t_reaction`: the first hold or retract
of a joint that moves the link, from `Simulator.hold`) and the time the link stopped
(`t_stopped`: the contact point's speed below `STOP_SPEED` after the reaction began, or after
first touch when nothing reacts), and a per-cycle force trace (largest force of each control
cycle) so the share of the peak that came after a flag can be computed later. Times are s of
the session clock; forces N; `point` (3,) world m, where the peak acted (the contact
points of that step weighted by their force).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

__all__ = [
    "GAP",
    "MAX_CONTACT_RECORDS",
    "MAX_TRACE",
    "STOP_SPEED",
    "ContactKind",
    "ContactRecord",
    "Verdict",
]

ContactKind = Literal["transient", "quasi_static"]
Verdict = Literal["within", "exceeded"]
GAP = 0.05  # s without force that end a contact
STOP_SPEED = 0.02  # m/s: a contact point slower than this has stopped
MAX_TRACE = 2500  # control cycles of force trace kept per contact (20 s at 125 Hz)
MAX_CONTACT_RECORDS = 1000  # contact records kept (the oldest finished go first)
FORCE_EPS = 1e-6  # N: less than this is no force


@dataclass
class ContactRecord:
    """One robot-obstacle contact (see the module docstring for every field's meaning)."""

    contact_id: int
    obstacle_id: int
    link: str
    region: str
    mount: str
    stiffness: float  # N/m, the region's
    limit: float  # N, the region's limit for this kind of contact
    t_contact: float
    approach_speed: float = 0.0
    t_end: float | None = None
    t_last: float = 0.0  # s, last step with force
    peak_force: float = 0.0
    t_peak: float = 0.0
    impulse: float = 0.0
    energy: float = 0.0
    max_compression: float = 0.0  # m, of the obstacle's spring
    t_reaction: float | None = None
    t_stopped: float | None = None
    point: tuple[float, ...] = ()  # (3,) world m: where the peak force acted (force-weighted)
    trace_t0: float = 0.0  # s, start of the first cycle in `trace`
    trace: list[float] = field(default_factory=list)  # N, largest force per control cycle
    cycle_dt: float = 0.008

    @property
    def kind(self) -> ContactKind:
        """Fixed obstacles clamp (quasi-static); free ones recoil (transient)."""
        return "quasi_static" if self.mount == "fixed" else "transient"

    @property
    def verdict(self) -> Verdict:
        return "within" if self.peak_force <= self.limit else "exceeded"

    @property
    def open(self) -> bool:
        return self.t_end is None

    def force_until(self, t: float) -> float:
        """Largest force (N) of the control cycles that started before session time `t`."""
        n = int(np.floor((t - self.trace_t0) / self.cycle_dt + 1e-9))
        if n <= 0 or not self.trace:
            return 0.0
        return float(max(self.trace[: min(n, len(self.trace))]))

    def after_flag_share(self, t_flag: float | None) -> float | None:
        """Share of the peak force that came after `t_flag` (s): (peak − largest force
        before the flag) / peak, 0..1, what an instant reaction at the flag would have saved
        at best. None without a flag or a force."""
        if t_flag is None or self.peak_force <= 0:
            return None
        return max(0.0, (self.peak_force - self.force_until(t_flag)) / self.peak_force)

    def to_dict(self) -> dict[str, Any]:
        """The `GET /api/contacts` object (before the session adds the detector's side)."""
        end = self.t_end
        return {
            "contact_id": self.contact_id,
            "obstacle_id": self.obstacle_id,
            "link": self.link,
            "region": self.region,
            "mount": self.mount,
            "kind": self.kind,
            "status": "contact" if end is None else "done",
            "t_contact": self.t_contact,
            "t_end": end,
            "duration": round((self.t_last if end is None else end) - self.t_contact, 9),
            "peak_force": float(self.peak_force),
            "t_peak": self.t_peak,
            "point": list(self.point),
            "impulse": float(self.impulse),
            "energy": float(self.energy),
            "max_compression": float(self.max_compression),
            "approach_speed": float(self.approach_speed),
            "stiffness": self.stiffness,
            "limit": self.limit,
            "verdict": self.verdict,
            "t_reaction": self.t_reaction,
            "t_stopped": self.t_stopped,
        }
