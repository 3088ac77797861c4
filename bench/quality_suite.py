"""Which runs the campaign simulates (`full` and `--quick`), and which seeds do what.

Seeds >= 100 are reported; seeds < 100 are for calibration only (anything a
setting fits is fitted on them), so no reported number comes from data a
setting was tuned on.
"""

from __future__ import annotations

from .quality_runs import HIT_LINKS, INTENSITIES, MOTIONS, STANDING_MOTIONS, RunSpec, hit_schedule

HIT_SPACING = 1.5  # s between hits: 1 s of propagation window, then 0.5 s clear


def _hit_runs(motions, seeds, mounted, role, links=HIT_LINKS, intensities=INTENSITIES):
    out = []
    for motion in motions:
        for seed in seeds:
            sched = hit_schedule(seed, links, intensities, HIT_SPACING)
            duration = sched[-1][0] + HIT_SPACING + 1.0
            out.append(RunSpec(motion, seed, mounted, duration, sched, role))
    return out


def _free_runs(motions, seeds, mounted, minutes_each, role):
    return [
        RunSpec(motion, seed, mounted, 60.0 * minutes_each, (), role)
        for motion in motions
        for seed in seeds
    ]


def full_suite(minutes: float = 10.0, seeds: int = 3) -> list[RunSpec]:
    """The campaign: hits on 14 links × 3 intensities in every motion and teleop
    (`seeds` seeds mounted, 2 standing), `minutes` contact-free minutes per motion
    mounted (in 2-minute runs) and half as many standing (1-minute runs); plus the
    calibration runs."""
    report = list(range(100, 100 + seeds))
    chunks = max(1, round(minutes / 2.0))
    free_seeds = list(range(110, 110 + chunks))
    runs = _hit_runs(MOTIONS, report, True, "report")
    runs += _hit_runs(STANDING_MOTIONS, report[:2], False, "report")
    runs += _free_runs(MOTIONS, free_seeds, True, minutes / chunks, "report")
    runs += _free_runs(STANDING_MOTIONS, list(range(130, 130 + chunks)), False, 1.0, "report")
    runs += calibration_suite()
    return runs


def calibration_suite() -> list[RunSpec]:
    """Runs kept apart for fitting (seeds < 100)."""
    runs = _free_runs(MOTIONS, [10, 12, 13], True, 1.5, "calibrate")
    runs += _free_runs(STANDING_MOTIONS, [11, 14, 15, 16], False, 1.0, "calibrate")
    # Teleop's rare residual peaks (a brake starting in an awkward pose) need more of it
    # than the other motions: 10 more minutes mounted, 2 standing.
    runs += _free_runs(("teleop",), [30, 31, 32, 33, 34], True, 2.0, "calibrate")
    runs += _free_runs(("teleop",), [35, 36], False, 1.0, "calibrate")
    runs += _hit_runs(MOTIONS, [20], True, "calibrate")
    return runs


def quick_suite() -> list[RunSpec]:
    """A few hits and a few seconds of each motion: the suite's smoke test."""
    links = ("r_arm_wr_p_link", "head_p_link", "l_leg_kn_p_link")
    runs = _hit_runs(("idle", "wave"), [100], True, "report", links, ("light", "hard"))
    runs += _free_runs(MOTIONS, [110], True, 4.0 / 60.0, "report")
    runs += _hit_runs(("idle",), [100], False, "report", ("chest_link",), ("hard",))
    runs += _free_runs(MOTIONS, [10], True, 3.0 / 60.0, "calibrate")
    return runs
