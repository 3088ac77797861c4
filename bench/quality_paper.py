"""The paper's Figures 2 and 3 scenarios on the simulator, as tables in the paper's form.

Ramirez-Serrano & Moghaddasi list, per experiment, the joints the detector flagged and
when (s after the hit). In THORMANG3 IDs (../shared/robot/README.md):

- Figure 2, idle: a light mallet hit near joint 13 (right wrist pitch): detections on
  29, 4, 5, 13, 9, 11, 30 between 0.188 s and 1.152 s;
- Figure 2, moving: the head sweeps, light hit on joint 29: detections on 28, 29, 7, 5,
  31, 9, 11, 27 between 0.222 s and 0.422 s;
- Figure 3, idle: three hits in fast succession, right wrist (13), left hip (16), right
  ankle (25), light, medium, hard: first detection 0.02 s after the first hit.

Each scenario runs once per setting (the paper preset and the shipped one) on seed 150,
the joints listed in first-flag order with their time after the (first) contact.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, TypedDict

import numpy as np

if TYPE_CHECKING:
    from sim.config import MotionName

    from .quality_runs import HitPlan


class Scenario(TypedDict):
    """One of the paper's experiments: what runs, and what the paper reports."""

    title: str
    motion: MotionName
    hits: tuple[HitPlan, ...]  # (launch time s, link, intensity)
    paper_joints: list[int] | None  # THORMANG3 IDs in the paper's detection order
    paper_times: str


PAPER: dict[str, Scenario] = {
    "fig2-idle": {
        "title": "Figure 2, idle: light hit on the right wrist (joint 13)",
        "motion": "idle",
        "hits": ((3.0, "r_arm_wr_p_link", "light"),),
        "paper_joints": [29, 4, 5, 13, 9, 11, 30],
        "paper_times": "0.188 s … 1.152 s",
    },
    "fig2-moving": {
        "title": "Figure 2, moving: head sweeping, light hit on the head (joint 29)",
        "motion": "head_sweep",
        "hits": ((3.5, "head_p_link", "light"),),
        "paper_joints": [28, 29, 7, 5, 31, 9, 11, 27],
        "paper_times": "0.222 s … 0.422 s",
    },
    "fig3": {
        "title": "Figure 3, idle: right wrist light, left hip medium, right ankle hard",
        "motion": "idle",
        "hits": (
            (3.0, "r_arm_wr_p_link", "light"),
            (3.15, "l_leg_hip_y_link", "medium"),
            (3.3, "r_leg_an_r_link", "hard"),
        ),
        "paper_joints": None,
        "paper_times": "first detection 0.02 s after the first hit",
    },
}
LISTEN = 1.2  # s after the first contact in which flags are listed (the paper's 1.152 s)


def scenario(key: str, cfg, seed: int = 150) -> dict:
    """Run one scenario with `cfg`; the flagged joints in first-flag order with times."""
    from detector import Detector
    from sim import SimConfig, Simulator

    from .quality_runs import step_with_hits

    sc = PAPER[key]
    s = Simulator(SimConfig(seed=seed, motion=sc["motion"]))
    ids = np.array([j.id for j in s.joints])
    det = None
    terms = None
    det = Detector(cfg, n_joints=len(ids), joint_ids=ids)
    if cfg.uses_residual:
        from sim.dynamics import DynamicsModel, MomentumTerms

        terms = MomentumTerms(DynamicsModel(mounted=True), dt=s.cfg.control_dt)
    schedule = sorted(sc["hits"])
    end = schedule[-1][0] + 0.1 + LISTEN
    first: dict[int, float] = {}
    times, flags = [], []
    while s.t < end:
        x, out = step_with_hits(s, det, terms, schedule)
        times.append(x.t)
        flags.append(out.collision.copy())
    contacts = [h.t_contact for h in s.hits if h.t_contact is not None]
    t0 = min(contacts) if contacts else np.nan
    t = np.array(times)
    f = np.array(flags)
    window = (t >= t0 - 0.008) & (t <= t0 + LISTEN)
    before = f[(t < t0 - 0.008) & (t >= t0 - LISTEN)].any(axis=0)
    for k in np.flatnonzero(window):
        for j in np.flatnonzero(f[k]):
            first.setdefault(int(ids[j]), float(t[k] - t0))
    order = sorted(first.items(), key=lambda kv: kv[1])
    return {
        "key": key,
        "joints": order,
        "contacts": [c - t0 for c in contacts],
        "flagged_before": [int(i) for i in ids[before]],
    }


def reproduce(res, keys=tuple(PAPER)) -> dict:
    """The scenarios `keys` with the paper preset and the winner."""
    out = {}
    for name in dict.fromkeys(["paper", res.winner]):
        cfg = res.configs[name]["mounted"]
        out[name] = {key: scenario(key, cfg) for key in keys}
    return out


def paper_lines(paper: dict) -> list[str]:
    lines = [
        "## The paper's Figures 2 and 3 on the simulator (mounted, seed 150)",
        "",
        "Joints in first-flag order with the time of their first flag after the (first) "
        f"contact, up to {LISTEN} s; the paper's numbers beside them (its IDs 30/31 are the "
        "grippers, not simulated).",
        "",
    ]
    keys = next(iter(paper.values())).keys() if paper else ()
    for key, sc in ((k, PAPER[k]) for k in keys):
        lines += [
            f"### {sc['title']}",
            "",
            "| detector | joints (time after the hit, s) |",
            "|---|---|",
        ]
        pj = sc["paper_joints"]
        cells = ", ".join(map(str, pj)) if pj else "–"
        lines.append(f"| the paper's experiment | {cells} ({sc['paper_times']}) |")
        for name, per in paper.items():
            r = per[key]
            cells = ", ".join(f"{j} ({dt:.3f})" for j, dt in r["joints"]) or "none"
            extra = ""
            if len(r["contacts"]) > 1:
                extra = " — contacts at " + ", ".join(f"{c:.3f}" for c in r["contacts"]) + " s"
            lines.append(f"| {name} | {cells}{extra} |")
        lines.append("")
    return lines
