"""Scoring detections against ground truth (pure numpy, no I/O).

What counts (docs/detector.md, "Scoring"):

- A hit is *detected* when a joint on its load path (the chain from the hit
  link to the pelvis, plus the stance legs of a free-standing robot) flags
  within `ScoringConfig.detect_within` s of contact (from contact on).
  Its *latency* is that first load-path flag's time minus the contact time.
- Flags in `[t_contact − lead, t_contact + after]` of any hit are the hit's
  (on its load path or propagated elsewhere): never false alarms.
- A *false alarm* is an event onset — flags grouped into events as
  `EventTracker` does (a new event once no joint flagged for `quiet` s) —
  with no hit inside that window.
- *Isolation*: the hit's proximal joint (the one moving the hit link, or the
  first actuated joint towards the pelvis) flags within `detect_within`; the
  first joint(s) flagged after contact include a load-path joint.
- Recall counts *observable* hits only (some joint's Jᵀ F at contact above its
  torque noise); unobservable hits are reported apart.

    truth = [HitTruth(hit_id=1, t_contact=2.0, intensity="hard", observable=True,
                      load_path=frozenset({1, 3, 5}), proximal=5)]
    run = score_run(t, flags, joint_ids, truth, duration=60.0)   # t (T,), flags (T, n)
    summary = summarize([run, ...])                            # recall, latency, FA/min
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "HitResult",
    "HitTruth",
    "RunScore",
    "ScoringConfig",
    "Summary",
    "event_onsets",
    "score_run",
    "summarize",
]


@dataclass(frozen=True)
class ScoringConfig:
    """Windows of the scoring, s.

    Attributes:
        detect_within: a load-path flag this long after contact (inclusive) detects the hit.
        lead: flags this long before contact still belong to the hit (the contact time is
            that of a 1 ms physics step; the flag's is the end of an 8 ms cycle).
        after: flags (anywhere) up to this long after contact belong to the hit:
            propagation through the body, the reaction, the mallet's rebound.
        quiet: s without a flag after which the next flag opens a new event
            (`EventConfig.quiet`).
    """

    detect_within: float = 0.1
    lead: float = 0.008
    after: float = 1.0
    quiet: float = 0.3

    def __post_init__(self) -> None:
        for name in ("detect_within", "lead", "after", "quiet"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number of seconds >= 0, got {v!r}")
        if self.after < self.detect_within:
            raise ValueError(
                f"after ({self.after}) must be >= detect_within ({self.detect_within})"
            )


@dataclass(frozen=True)
class HitTruth:
    """Ground truth of one hit.

    `t_contact` s (None: the mallet missed, the hit is not scored);
    `intensity` a label ("light", "medium", "hard", ...); `observable`: some
    joint's Jᵀ F at contact exceeds its torque noise; `load_path`: joint IDs
    of the load path; `proximal`: the joint ID nearest the contact (None if
    the hit link is the pelvis); `load_sigmas`: the hit's largest load on a
    joint in standard deviations of that joint's torque reading (nan: not
    known), for reports of hits near the noise.
    """

    hit_id: int
    t_contact: float | None
    intensity: str
    observable: bool
    load_path: frozenset[int]
    proximal: int | None = None
    link: str = ""
    group: str = ""  # free label for summaries, e.g. the motion or "standing"
    load_sigmas: float = math.nan


@dataclass(frozen=True)
class HitResult:
    """How one hit was seen. `latency` s (None when missed)."""

    truth: HitTruth
    detected: bool
    latency: float | None
    proximal_flagged: bool
    first_on_path: bool
    flagged_ids: tuple[int, ...]  # every joint flagged in the hit's window, first-flag order


@dataclass(frozen=True)
class RunScore:
    """One run scored: its hits and its false alarms.

    `duration` s of scored time; `clear_duration` s of it outside every hit's
    window (the denominator of the false-alarm rate); `false_alarm_times` s,
    event onsets with no hit.
    """

    hits: tuple[HitResult, ...]
    false_alarm_times: tuple[float, ...]
    duration: float
    clear_duration: float
    group: str = ""

    @property
    def false_alarms(self) -> int:
        return len(self.false_alarm_times)


def event_onsets(t: np.ndarray, any_flag: np.ndarray, quiet: float) -> np.ndarray:
    """Indices of the cycles that open an event (`any_flag` `(T,)`, `t` `(T,)` s,
    increasing), as `EventTracker` opens them: a flag opens a new event when a cycle
    without flags came at least `quiet` s after the previous flag (it closed the event)."""
    idx = np.flatnonzero(any_flag)
    if idx.size == 0:
        return idx
    # The cycle before each next flag is unflagged when the flags are not adjacent.
    closed = t[idx[1:] - 1] - t[idx[:-1]] >= quiet
    return idx[np.r_[True, closed]]


def _check(t: np.ndarray, flags: np.ndarray, joint_ids: np.ndarray) -> None:
    if t.ndim != 1 or flags.ndim != 2 or flags.shape[0] != t.shape[0]:
        raise ValueError(f"need t (T,) and flags (T, n); got {t.shape} and {flags.shape}")
    if joint_ids.shape != (flags.shape[1],):
        raise ValueError(f"joint_ids must be ({flags.shape[1]},), got {joint_ids.shape}")
    if t.size > 1 and not (np.diff(t) > 0).all():
        raise ValueError("t must be strictly increasing")


def score_run(
    t: Sequence[float] | np.ndarray,
    flags: np.ndarray,
    joint_ids: Sequence[int] | np.ndarray,
    hits: Iterable[HitTruth] = (),
    cfg: ScoringConfig | None = None,
    duration: float | None = None,
    group: str = "",
    exclude: Sequence[tuple[float, float]] = (),
) -> RunScore:
    """Score final flags `flags` `(T, n)` bool at cycle times `t` `(T,)` s.

    `joint_ids` `(n,)`: IDs of the columns. `duration`: s of scored time
    (default the span of `t` plus one cycle). Hits without contact are skipped.
    `exclude`: spans (s) of other real contact (e.g. the robot touching itself):
    event onsets inside them are not false alarms and their time is not clear time.
    """
    cfg = cfg or ScoringConfig()
    t = np.asarray(t, dtype=float)
    flags = np.asarray(flags, dtype=bool)
    ids = np.asarray(joint_ids)
    _check(t, flags, ids)
    hits = [h for h in hits if h.t_contact is not None]
    if duration is None:
        duration = float(t[-1] - t[0] + (t[1] - t[0] if t.size > 1 else 0.0)) if t.size else 0.0
    results = tuple(_score_hit(t, flags, ids, h, cfg) for h in hits)

    onsets = t[event_onsets(t, np.any(flags, axis=1), cfg.quiet)]
    covered = np.zeros(onsets.shape, dtype=bool)
    spans = [
        (h.t_contact - cfg.lead, h.t_contact + cfg.after) for h in hits if h.t_contact is not None
    ]
    spans += [(float(lo), float(hi)) for lo, hi in exclude]
    for lo, hi in spans:
        covered |= (onsets >= lo) & (onsets <= hi)
    clear = duration - _union_length(spans, float(t[0]) if t.size else 0.0, duration)
    return RunScore(
        hits=results,
        false_alarm_times=tuple(float(x) for x in onsets[~covered]),
        duration=float(duration),
        clear_duration=max(float(clear), 0.0),
        group=group,
    )


def _union_length(spans: list[tuple[float, float]], t0: float, duration: float) -> float:
    """Length of the union of `spans` inside `[t0, t0 + duration]`."""
    total, end = 0.0, -np.inf
    for lo, hi in sorted(spans):
        lo, hi = max(lo, t0, end), min(hi, t0 + duration)
        if hi > lo:
            total += hi - lo
            end = hi
    return total


def _score_hit(
    t: np.ndarray, flags: np.ndarray, ids: np.ndarray, h: HitTruth, cfg: ScoringConfig
) -> HitResult:
    tc = float(h.t_contact)  # type: ignore[arg-type]
    window = (t >= tc - cfg.lead) & (t <= tc + cfg.after)
    rows = np.flatnonzero(window)
    sub = flags[rows]
    first = np.where(sub.any(axis=0), sub.argmax(axis=0), -1)  # (n,) first flagged row
    flagged = np.flatnonzero(first >= 0)
    order = flagged[np.argsort(first[flagged], kind="stable")]
    flagged_ids = tuple(int(i) for i in ids[order])
    on_path = np.isin(ids, list(h.load_path))
    in_time = first >= 0
    if rows.size:
        in_time &= t[rows[np.maximum(first, 0)]] <= tc + cfg.detect_within
    det_cols = np.flatnonzero(on_path & in_time)
    detected = det_cols.size > 0
    latency = None
    if detected:
        k = rows[first[det_cols].min()]
        latency = max(float(t[k]) - tc, 0.0)
    prox = False
    if h.proximal is not None:
        col = np.flatnonzero(ids == h.proximal)
        prox = bool(col.size and in_time[col[0]])
    first_on_path = False
    if flagged.size:
        earliest = first[flagged].min()
        first_on_path = bool((on_path & (first == earliest)).any())
    return HitResult(h, detected, latency, prox, first_on_path, flagged_ids)


@dataclass(frozen=True)
class Summary:
    """Metrics over many runs (one setting).

    `recall[intensity]`: detected / observable hits; `counts[intensity]`:
    observable hits; `unobservable` hits and how many of them were still
    flagged; latencies s of detected observable hits; false alarms per
    minute of clear time, overall and per group; isolation rates over
    detected hits.
    """

    recall: dict[str, float]
    counts: dict[str, int]
    detected: dict[str, int]
    unobservable: int
    unobservable_flagged: int
    latencies: np.ndarray
    latency_median: float
    latency_p95: float
    false_alarms: int
    clear_minutes: float
    false_alarms_per_minute: float
    fa_per_minute_by_group: dict[str, float] = field(default_factory=dict)
    fa_by_group: dict[str, int] = field(default_factory=dict)
    minutes_by_group: dict[str, float] = field(default_factory=dict)
    proximal_rate: float = math.nan
    first_on_path_rate: float = math.nan

    def to_dict(self) -> dict:
        """JSON-able (latencies as a list)."""
        out = dict(self.__dict__)
        out["latencies"] = [float(x) for x in self.latencies]
        return out


def summarize(runs: Iterable[RunScore]) -> Summary:
    """Aggregate run scores: recall by intensity on observable hits, latency median/p95,
    false alarms per minute (overall, and per `RunScore.group`), isolation rates."""
    runs = list(runs)
    results = [r for run in runs for r in run.hits]
    obs = [r for r in results if r.truth.observable]
    counts: dict[str, int] = {}
    detected: dict[str, int] = {}
    for r in obs:
        key = r.truth.intensity
        counts[key] = counts.get(key, 0) + 1
        detected[key] = detected.get(key, 0) + int(r.detected)
    recall = {k: detected[k] / counts[k] for k in counts}
    lat = np.array([r.latency for r in obs if r.detected], dtype=float)
    hit_det = [r for r in obs if r.detected]
    fa_g: dict[str, int] = {}
    min_g: dict[str, float] = {}
    for run in runs:
        fa_g[run.group] = fa_g.get(run.group, 0) + run.false_alarms
        min_g[run.group] = min_g.get(run.group, 0.0) + run.clear_duration / 60.0
    fa = sum(fa_g.values())
    minutes = sum(min_g.values())
    return Summary(
        recall=recall,
        counts=counts,
        detected=detected,
        unobservable=sum(not r.truth.observable for r in results),
        unobservable_flagged=sum((not r.truth.observable) and r.detected for r in results),
        latencies=lat,
        latency_median=float(np.median(lat)) if lat.size else math.nan,
        latency_p95=float(np.percentile(lat, 95)) if lat.size else math.nan,
        false_alarms=fa,
        clear_minutes=minutes,
        false_alarms_per_minute=fa / minutes if minutes > 0 else math.nan,
        fa_per_minute_by_group={g: fa_g[g] / m if m > 0 else math.nan for g, m in min_g.items()},
        fa_by_group=fa_g,
        minutes_by_group=min_g,
        proximal_rate=(
            sum(r.proximal_flagged for r in hit_det) / len(hit_det) if hit_det else math.nan
        ),
        first_on_path_rate=(
            sum(r.first_on_path for r in hit_det) / len(hit_det) if hit_det else math.nan
        ),
    )
