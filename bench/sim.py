"""Simulator speed headless, and the mallet's measured forces.

    .venv/bin/python -m bench.sim                # cycles/s and real-time factor
    .venv/bin/python -m bench.sim --hits         # also peak force / impulse per intensity

Speed: control cycles per second of ``Simulator.step()`` (one 8 ms cycle: 8 physics steps,
the servo/sensor model, the motion generator) and the real-time factor (simulated s per
wall s), medians over repeats, for idle, head_sweep, and idle with a mallet hit in every
second (the per-step contact accounting). Both by wall clock and by the process's CPU time:
on a shared machine the CPU-time figure is what one core sustains.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from sim import SimConfig, Simulator
from sim.config import MotionName
from sim.mallet import INTENSITY_SPEED


def _speed(
    motion: MotionName, cycles: int, repeats: int, hits: bool = False
) -> tuple[float, float]:
    """Median cycles/s over ``repeats``, by wall clock and by this process's CPU time."""
    wall, cpu = [], []
    for r in range(repeats):
        s = Simulator(SimConfig(seed=r, motion=motion))
        s.run(0.5)  # past the motion's fade-in and the first allocation
        t0, c0 = time.perf_counter(), time.process_time()
        for k in range(cycles):
            if hits and k % 125 == 0:
                s.hit("r_arm_wr_p_link", intensity="medium")
            s.step()
        wall.append(cycles / (time.perf_counter() - t0))
        cpu.append(cycles / (time.process_time() - c0))
    return statistics.median(wall), statistics.median(cpu)


def _hit_table() -> None:
    print(f"\n{'link':18s} {'intensity':9s} {'speed':>6s} {'peak N':>8s} {'impulse N·s':>12s}")
    for link in ("r_arm_wr_p_link", "r_leg_hip_p_link", "head_p_link"):
        for intensity, speed in INTENSITY_SPEED.items():
            s = Simulator(SimConfig(seed=1))
            s.run(0.5)
            s.hit(link, intensity=intensity)
            s.run(0.3)
            rec = s.hits[0]
            if rec.t_end is not None and rec.t_contact is not None:
                dur = (rec.t_end - rec.t_contact) * 1e3
            else:
                dur = float("nan")
            print(
                f"{link:18s} {intensity:9s} {speed:6.1f} {rec.peak_force:8.1f} "
                f"{rec.impulse:12.3f}   contact {dur:.0f} ms"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=2500, help="cycles per repeat")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--hits", action="store_true", help="also measure the mallet intensities")
    args = ap.parse_args()
    dt = SimConfig().control_dt
    print(f"load average: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(
        f"{'scenario':22s} {'cycles/s':>10s} {'real-time x':>12s}"
        f" {'cycles/s CPU':>13s} {'real-time x CPU':>16s}"
    )
    scenarios: tuple[tuple[str, MotionName, bool], ...] = (
        ("idle", "idle", False),
        ("head_sweep", "head_sweep", False),
        ("idle + hit every 1 s", "idle", True),
    )
    for label, motion, hits in scenarios:
        wall, cpu = _speed(motion, args.cycles, args.repeats, hits)
        print(f"{label:22s} {wall:10.0f} {wall * dt:12.1f} {cpu:13.0f} {cpu * dt:16.1f}")
    if args.hits:
        _hit_table()


if __name__ == "__main__":
    main()
