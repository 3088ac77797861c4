"""Simulator speed headless, against the raw physics, and the mallet's measured forces.

    .venv/bin/python -m bench.sim                # per scenario: cycles/s, × real time, × raw
    .venv/bin/python -m bench.sim --hits         # also peak force / impulse per intensity

Speed: control cycles per second of ``Simulator.step()`` (one 8 ms cycle: 8 physics steps,
the servo/sensor model, the motion generator, contact accounting) and the real-time factor
(simulated s per wall s), medians over repeats, by wall clock and by the process's CPU time
(on a shared machine the CPU-time figure is what one core sustains); and the step's time
against the raw physics of the same cycle (`step_vs_raw`): every motion, teleoperation and
a mallet hit every second, mounted and standing.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from typing import Any, cast

import mujoco
import numpy as np

from sim import SimConfig, Simulator
from sim.config import MOTIONS, MotionName
from sim.mallet import INTENSITY_SPEED

#: Scenarios: every motion, scripted teleoperation, idle with a mallet hit every second.
SCENARIOS: tuple[str, ...] = (*MOTIONS, "teleop", "idle+hits")
#: Teleoperation script: (joint, rad) targets, a new one every 0.8 s (100 cycles).
_TELEOP = (
    {"r_arm_el_y": 0.5, "head_y": 0.6},
    {"r_arm_el_y": -0.3, "head_y": -0.6, "l_arm_sh_p1": -0.2},
    {"torso_y": 0.3, "r_arm_wr_r": 0.4},
)


def _driven(scenario: str, mounted: bool, seed: int) -> tuple[Simulator, Any]:
    """A simulator past its fade-in and a per-cycle driver `drive(k)` for `scenario`."""
    motion = cast(MotionName, scenario if scenario in MOTIONS else "idle")
    s = Simulator(SimConfig(seed=seed, motion=motion, mounted=mounted))
    s.run(1.0)  # past the motion's fade-in and the first allocations

    def drive(k: int) -> None:
        if scenario == "teleop" and k % 100 == 0:
            s.set_targets(_TELEOP[(k // 100) % len(_TELEOP)])
        elif scenario == "idle+hits" and k % 125 == 0:
            s.hit("r_arm_wr_p_link", intensity="medium")

    return s, drive


def step_vs_raw(scenario: str, mounted: bool, cycles: int, seed: int = 0) -> dict[str, Any]:
    """Median µs of `Simulator.step` and of the raw physics of the same cycle: `substeps`
    `mj_step` of the same model on a second MjData kept in lockstep (a copy of the state
    after warm-up, fed the same `ctrl` every cycle, so the solver does the same work),
    interleaved cycle by cycle so that load from other processes hits both alike;
    ``ratio``: the median over cycles of step / raw physics of that cycle.
    ``lockstep``: the two states still agree at the end (False once a hit's mallet, which
    only the simulator flies, has touched the robot)."""
    s, drive = _driven(scenario, mounted, seed)
    m, n = s.model, s.cfg.substeps
    raw = mujoco.MjData(m)
    mujoco.mj_copyData(raw, m, s.data)
    ours, theirs = np.empty(cycles), np.empty(cycles)
    pc = time.perf_counter
    for k in range(cycles):
        drive(k)
        t0 = pc()
        s.step()
        t1 = pc()
        raw.ctrl[:] = s.data.ctrl
        t2 = pc()
        mujoco.mj_step(m, raw, n)
        t3 = pc()
        ours[k], theirs[k] = t1 - t0, t3 - t2
    o, r = float(np.median(ours)) * 1e6, float(np.median(theirs)) * 1e6
    lockstep = bool(np.array_equal(raw.qpos, s.data.qpos))
    # The ratio cycle by cycle (each step against the raw physics right after it), then
    # the median: a burst of load from elsewhere hits both halves of a pair alike.
    ratio = float(np.median(ours / theirs))
    return {"step_median_us": o, "raw_physics_median_us": r, "ratio": ratio, "lockstep": lockstep}


def step_vs_raw_table(cycles: int, repeats: int) -> dict[str, dict[str, Any]]:
    """`step_vs_raw` for every scenario, mounted and standing: ``"mounted/wave"`` -> the
    medians over `repeats` (seeds 0..repeats-1) of its figures, and ``ratios`` (each)."""
    out: dict[str, dict[str, Any]] = {}
    for mounted in (True, False):
        for scenario in SCENARIOS:
            runs = [step_vs_raw(scenario, mounted, cycles, seed) for seed in range(repeats)]
            key = f"{'mounted' if mounted else 'standing'}/{scenario}"
            out[key] = {
                f: statistics.median(r[f] for r in runs)
                for f in ("step_median_us", "raw_physics_median_us", "ratio")
            }
            out[key]["ratios"] = [round(r["ratio"], 4) for r in runs]
            out[key]["lockstep"] = all(r["lockstep"] for r in runs)
    return out


def _speed(scenario: str, mounted: bool, cycles: int, repeats: int) -> tuple[float, float]:
    """Median cycles/s over ``repeats``, by wall clock and by this process's CPU time."""
    wall, cpu = [], []
    for r in range(repeats):
        s, drive = _driven(scenario, mounted, r)
        t0, c0 = time.perf_counter(), time.process_time()
        for k in range(cycles):
            drive(k)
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
    ap.add_argument("--cycles", type=int, default=1000, help="cycles per repeat")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--hits", action="store_true", help="also measure the mallet intensities")
    args = ap.parse_args()
    dt = SimConfig().control_dt
    print(f"load average: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(
        f"{'scenario':20s} {'cycles/s':>9s} {'real-time x':>12s} {'cycles/s CPU':>13s}"
        f" {'real-time x CPU':>16s} {'step µs':>8s} {'raw µs':>7s} {'x raw':>6s}"
    )
    for mounted in (True, False):
        for scenario in SCENARIOS:
            wall, cpu = _speed(scenario, mounted, args.cycles, args.repeats)
            runs = [step_vs_raw(scenario, mounted, args.cycles, r) for r in range(args.repeats)]
            o, r, x = (
                statistics.median(f[k] for f in runs)
                for k in ("step_median_us", "raw_physics_median_us", "ratio")
            )
            label = f"{'mounted' if mounted else 'standing'}/{scenario}"
            print(
                f"{label:20s} {wall:9.0f} {wall * dt:12.1f} {cpu:13.0f} {cpu * dt:16.1f}"
                f" {o:8.0f} {r:7.0f} {x:6.3f}"
            )
    if args.hits:
        _hit_table()


if __name__ == "__main__":
    main()
