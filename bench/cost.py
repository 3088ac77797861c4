"""Check the detector's cost limits: the worst step at the corners of the allowed settings.

    python -m bench.cost [--joints 30] [--cycles 600]

For each corner of the limits in `detector.config` (MAX_WINDOW, MAX_HAMPEL_WINDOW,
MAX_WINDOW_WORK), both update modes: the median step, and the median of the costliest
kind of step (a block's threshold recompute; every sliding step is one), against the
budget of a quarter of the 8 ms control cycle. Medians, not maxima: the machines are
shared. Prints a table; exits 1 if the costliest kind exceeds the budget.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from detector import Detector, DetectorConfig, Update
from detector.config import MAX_HAMPEL_WINDOW, MAX_WINDOW, MAX_WINDOW_WORK

BUDGET_MS = 2.0  # a quarter of the 8 ms control cycle


def corners() -> list[tuple[int, int]]:
    h_at_max_window = max(
        h for h in range(1, MAX_HAMPEL_WINDOW + 1, 2) if MAX_WINDOW * h <= MAX_WINDOW_WORK
    )
    w_at_max_hampel = MAX_WINDOW_WORK // MAX_HAMPEL_WINDOW
    return [(20, 9), (MAX_WINDOW, h_at_max_window), (w_at_max_hampel, MAX_HAMPEL_WINDOW)]


def measure(
    window: int, hampel: int, update: Update, joints: int, cycles: int
) -> tuple[float, float]:
    rng = np.random.default_rng(0)
    det = Detector(DetectorConfig(window=window, hampel_window=hampel, update=update), joints)
    for _ in range(window + 1):
        det.step(*rng.normal(size=(4, joints)))
    n = max(cycles, 12 * window) if update == "block" else cycles
    times = np.empty(n)
    start = det.samples_held
    for k in range(n):
        x = rng.normal(size=(4, joints))
        t0 = time.perf_counter()
        det.step(*x)
        times[k] = time.perf_counter() - t0
    if update == "block":
        costly = times[(start + np.arange(n)) % window == 0]
    else:
        costly = times
    return float(np.median(times) * 1e3), float(np.median(costly) * 1e3)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--joints", type=int, default=30)
    p.add_argument("--cycles", type=int, default=600)
    args = p.parse_args(argv)
    over = False
    print(f"budget: worst step <= {BUDGET_MS} ms for {args.joints} joints")
    print("update   window  hampel   median ms  costly ms  costly/budget")
    updates: tuple[Update, ...] = ("block", "sliding")
    for update in updates:
        for w, h in corners():
            med, worst = measure(w, h, update, args.joints, args.cycles)
            over |= worst > BUDGET_MS
            print(f"{update:8s} {w:6d} {h:7d} {med:11.3f} {worst:10.3f} {worst / BUDGET_MS:12.2f}")
    return 1 if over else 0


if __name__ == "__main__":
    sys.exit(main())
