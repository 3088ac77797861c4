"""Closed loop: a setting under the `hold` policy, where the reaction changes the command.

Offline scoring cannot judge a reaction that feeds itself (a false flag holds the
chain, the resume re-accelerates it, that flags again). Here the simulator, the
detector (`Detector.step`), the event tracker and `app.reaction.Reaction` run
together, as in the monitor's session loop, on each motion and teleop with two
hard hits. Per run: events, events not caused by a hit (self-triggered), the time
chains were held, and how much of the commanded motion was carried out compared
with the same run under the `monitor` policy (no reaction).
"""

from __future__ import annotations

import math
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from .quality_runs import (
    MOTIONS,
    TELEOP_PERIOD,
    HitPlan,
    RunMotion,
    _PathCheck,
    _teleop_targets,
    start_motion,
    step_with_hits,
)

CLOSED_SECONDS = 20.0
CLOSED_HITS: tuple[HitPlan, ...] = ((5.0, "r_arm_wr_p_link", "hard"), (12.0, "head_p_link", "hard"))
HIT_WINDOW = 1.0  # s after contact in which events are the hit's


def closed_loop_run(
    motion: RunMotion,
    cfg,
    policy: str,
    seed: int = 140,
    seconds: float = CLOSED_SECONDS,
    hits=CLOSED_HITS,
) -> dict:
    from app.reaction import Reaction
    from detector import Detector, EventConfig, EventTracker
    from sim import SimConfig, Simulator
    from sim.motions import switch_plan

    s = Simulator(SimConfig(seed=seed, motion=start_motion(motion)))
    ids = [j.id for j in s.joints]
    det = Detector(cfg, n_joints=len(ids), joint_ids=ids)
    terms = None
    if cfg.uses_residual:
        from sim.dynamics import DynamicsModel, MomentumTerms

        terms = MomentumTerms(DynamicsModel(mounted=True), dt=s.cfg.control_dt)
    tracker = EventTracker(EventConfig(quiet=0.3), joint_ids=ids)
    reaction = Reaction([j.name for j in s.joints], policy, hold_time=1.0)
    rng = np.random.default_rng(seed + 7919)
    path_free = _PathCheck(s) if motion == "teleop" else None
    next_teleop = 1.0 if motion == "teleop" else math.inf
    schedule = sorted(hits)
    n_cycles = round(seconds / s.cfg.control_dt)
    switches = switch_plan(seed, 1.0, seconds) if motion == "switch" else []
    travel = 0.0
    held_cycles = 0
    prev_des = None
    for _ in range(n_cycles):
        while switches and s.t >= switches[0][0] - 1e-9:
            s.set_motion(switches.pop(0)[1])
        if s.t >= next_teleop - 1e-9:
            s.set_targets(_teleop_targets(rng, path_free))
            next_teleop += TELEOP_PERIOD
        x, out = step_with_hits(s, det, terms, schedule)
        tracker.update(x.t, out.collision, out.conditions)
        change = reaction.update(x.t, out.collision)
        if change.resume:
            s.resume(list(change.resume))
        if change.hold:
            s.hold(list(change.hold))
        held_cycles += bool(reaction.held.any())
        if prev_des is not None:
            travel += float(np.abs(x.q_des - prev_des).sum())
        prev_des = x.q_des
    contacts = [h.t_contact for h in s.hits if h.t_contact is not None]
    onsets = [e.t_start for e in tracker.events]
    by_hit = [o for o in onsets if any(tc - 0.008 <= o <= tc + HIT_WINDOW for tc in contacts)]
    detected = sum(any(tc - 0.008 <= o <= tc + 0.1 for o in onsets) for tc in contacts)
    return {
        "motion": motion,
        "policy": policy,
        "events": len(onsets),
        "hit_events": len(by_hit),
        "self_triggered": len(onsets) - len(by_hit),
        "hits": len(contacts),
        "hits_detected": detected,
        "held_s": held_cycles * s.cfg.control_dt,
        "travel": travel,
        "seconds": seconds,
        "hit_plan": ", ".join(f"{link} at {at:g} s" for at, link, _ in sorted(hits)),
    }


def _pair(args) -> dict:
    motion, cfg, name, seconds, hits = args
    closed = closed_loop_run(motion, cfg, "hold", seconds=seconds, hits=hits)
    open_ = closed_loop_run(motion, cfg, "monitor", seconds=seconds, hits=hits)
    closed["setting"] = name
    closed["completion"] = closed["travel"] / open_["travel"] if open_["travel"] > 0 else 1.0
    return closed


def closed_loop_all(res, args) -> list[dict]:
    """The winner, the paper preset and the old default, on every motion, closed loop."""
    names = [res.winner] + [n for n in ("paper", "sim-floor") if n != res.winner]
    motions, seconds, hits = MOTIONS, CLOSED_SECONDS, CLOSED_HITS
    if args.quick:  # the suite's smoke test: the winner only, short
        names, motions, seconds = names[:1], ("teleop",), 4.0
        hits = ((2.5, "r_arm_wr_p_link", "hard"),)
    jobs = [(m, res.configs[n]["mounted"], n, seconds, hits) for n in names for m in motions]
    if args.jobs > 1:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            return list(pool.map(_pair, jobs))
    return [_pair(j) for j in jobs]


def closed_loop_lines(res) -> list[str]:
    lines = [
        "## Closed loop under the `hold` policy (mounted, seed 140)",
        "",
        f"{res.closed_loop[0]['seconds']:g} s per motion with {res.closed_loop[0]['hits']} "
        f"hard hit(s) ({res.closed_loop[0]['hit_plan']}); "
        "Simulator + `Detector.step` + `EventTracker` + `app.reaction.Reaction` (hold 1 s). "
        "Self-triggered = events not starting within 1 s of a hit's contact. Completion = "
        "commanded joint travel under `hold` ÷ the same run under `monitor`.",
        "",
        "| setting | motion | events | self-triggered | hits detected | held s | completion |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in res.closed_loop:
        lines.append(
            f"| {r['setting']} | {r['motion']} | {r['events']} | {r['self_triggered']} | "
            f"{r['hits_detected']}/{r['hits']} | {r['held_s']:.1f} | "
            f"{100 * r['completion']:.0f} % |"
        )
    lines.append("")
    return lines
