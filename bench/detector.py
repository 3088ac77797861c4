"""Detector benchmark (run on demand, never in the test suite).

    python -m bench.detector [--cycles N] [--minutes M] [--joints 29 100] [--sim] [--json FILE]

For 29 joints (and `--joints`), window=20, hampel_window=9, each figure beside a
straightforward reference measured in the same run, with the ratio:

- one streaming `Detector.step` per update mode (median, p99, µs) against the naive numpy
  detector below (recomputes the whole window every cycle); the detector's steps and the
  naive ones are interleaved so that load from other processes hits both alike; then the
  step alone on the same cycles (nothing between steps: its own tail, p99/median);
- batch `detect` per update mode (M joint-samples/s and × real time at 125 Hz) on
  `--minutes` of data, on every core (its default) and on one thread, against the
  pure-numpy path (`JOINTGUARD_KERNEL=numpy`, the reference and fallback) on the same
  data, repeats interleaved, medians;
- with `--sim`: `Simulator.step` against the 8 raw `mj_step` of its model;
- the kernel's compile (or cache load) time, and memory: the step's allocations after
  thousands of cycles (tracemalloc) and the batch's peak beyond its output.

`--json FILE` writes every figure for machines (`-` for stdout).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import tracemalloc
from typing import Any, cast

import numpy as np

from detector import Detector, DetectorConfig, _kernel, detect
from detector.hampel import MAD_SCALE
from detector.segments import cores


class NaiveSliding:
    """The obvious implementation: roll the window, recompute everything with
    `np.nanmedian` over NaN-padded local windows. Vectorised across joints."""

    def __init__(self, cfg: DetectorConfig, n: int) -> None:
        self.cfg, self.n, self.k = cfg, n, 0
        self.win = np.zeros((4, n, cfg.window))

    def step(self, q, qd, tau, q_des) -> np.ndarray:
        cfg, m = self.cfg, self.cfg.window
        cur = np.stack([q, qd, tau, q_des])
        flags = np.zeros(self.n, dtype=bool)
        if self.k >= m:
            p, _, t, d = self.win
            h = (cfg.hampel_window - 1) // 2
            padded = np.pad(t, ((0, 0), (h, h)), constant_values=np.nan)
            local = np.lib.stride_tricks.sliding_window_view(padded, cfg.hampel_window, axis=1)
            med = np.nanmedian(local, axis=2)
            mad = MAD_SCALE * np.nanmedian(np.abs(local - med[..., None]), axis=2)
            out = np.abs(t - med) > cfg.n_sigmas * mad
            filt = t.copy()
            idx = np.arange(m)
            for j in np.flatnonzero(out.any(axis=1)):  # rows with outliers: np.interp
                good = ~out[j]
                if good.any():
                    filt[j, out[j]] = np.interp(idx[out[j]], idx[good], t[j, good])
                else:
                    filt[j] = med[j]
            thr = np.stack(
                [
                    np.max(np.abs(np.diff(p, axis=1)), axis=1),
                    np.max(np.abs(p - d), axis=1),
                    np.max(np.abs(np.diff(filt, axis=1)), axis=1) / cfg.dt,
                ],
                axis=1,
            )
            prev = self.win[:, :, -1]
            v = np.stack(
                [np.abs(q - prev[0]), np.abs(q - q_des), np.abs(tau - prev[2]) / cfg.dt], axis=1
            )
            # (n, 3) reduced over axis 1: an (n,) array, never the scalar the stubs allow.
            flags = cast(np.ndarray, (v > thr).all(axis=1))
        self.win = np.roll(self.win, -1, axis=2)
        self.win[:, :, -1] = cur
        self.k += 1
        return flags


def synthetic(
    cycles: int, n: int, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Idle joints with sensor noise, glitches and a few impacts."""
    rng = np.random.default_rng(seed)
    q = rng.normal(0, 2e-4, (cycles, n))
    qd = rng.normal(0, 5e-3, (cycles, n))
    tau = np.round(rng.normal(0, 0.05, (cycles, n)) / 0.0134) * 0.0134
    tau[rng.random((cycles, n)) < 0.005] += rng.normal(0, 2, 1)
    for k in range(500, cycles, 1250):
        tau[k : k + 15, :5] += 3.0
        q[k : k + 15, :5] += 0.01
    return q, qd, tau, q.copy()


def _stats(us: list[float]) -> dict[str, float]:
    a = np.asarray(us)
    return {"median_us": float(np.median(a)), "p99_us": float(np.percentile(a, 99))}


def bench_step(cycles: int, n: int) -> dict[str, Any]:
    """Streaming step per update mode, interleaved with the naive detector."""
    sig = synthetic(cycles, n)
    out: dict[str, Any] = {}
    for update in ("block", "sliding"):
        cfg = DetectorConfig(update=update)
        det, naive = Detector(cfg, n_joints=n), NaiveSliding(cfg.replace(update="sliding"), n)
        ours, theirs = [], []
        agree = 0
        for k in range(cycles):
            row = [s[k] for s in sig]
            t0 = time.perf_counter()
            res = det.step(*row)
            t1 = time.perf_counter()
            ref = naive.step(*row)
            t2 = time.perf_counter()
            if k >= 2 * cfg.window:
                ours.append((t1 - t0) * 1e6)
                theirs.append((t2 - t1) * 1e6)
                agree += update == "sliding" and bool((res.collision == ref).all())
        # The same cycles on a fresh detector with nothing in between: the naive step's
        # work evicts the detector's state from the caches (median about 2× and the tail
        # longer when interleaved), which is the ratio's condition but not the step's own.
        fresh, alone = Detector(cfg, n_joints=n), []
        for k in range(cycles):
            row = [s[k] for s in sig]
            t0 = time.perf_counter()
            fresh.step(*row)
            if k >= 2 * cfg.window:
                alone.append((time.perf_counter() - t0) * 1e6)
        o, r, a = _stats(ours), _stats(theirs), _stats(alone)
        out[update] = {
            **o,
            "naive": r,
            "ratio_median": o["median_us"] / r["median_us"],
            "ratio_p99": o["p99_us"] / r["p99_us"],
            "p99_over_median": o["p99_us"] / o["median_us"],
            "alone": {**a, "p99_over_median": a["p99_us"] / a["median_us"]},
        }
        if update == "sliding":
            out[update]["flags_agree"] = f"{agree}/{len(ours)}"
    return out


def bench_detect(minutes: float, n: int, repeats: int) -> dict[str, Any]:
    """Batch throughput per update mode: the active path on every core (`detect`'s
    default) and on one, against the numpy path; repeats interleaved, medians."""
    cycles = int(minutes * 60 * 125)
    sig = synthetic(cycles, n, seed=1)
    active = _kernel.name()
    threads = cores() if active != "numpy" else 1
    out: dict[str, Any] = {"cycles": cycles, "threads": threads}
    runs = {"all": (active, None), "one": (active, 1), "numpy": ("numpy", None)}
    if threads == 1:
        del runs["one"]
    for update in ("block", "sliding"):
        cfg = DetectorConfig(update=update)
        times: dict[str, list[float]] = {key: [] for key in runs}
        for _ in range(repeats):
            for key, (impl, workers) in runs.items():
                _kernel.use(impl)  # type: ignore[arg-type]
                t0 = time.perf_counter()
                detect(*sig, cfg, workers=workers)
                times[key].append(time.perf_counter() - t0)
        _kernel.use(active)  # type: ignore[arg-type]
        med = {k: float(np.median(v)) for k, v in times.items()}
        one = med.get("one", med["all"])
        out[update] = {
            "seconds": med["all"],
            "mjs_per_s": cycles * n / med["all"] / 1e6,
            "x_real_time": cycles / 125 / med["all"],
            "one_thread_mjs_per_s": cycles * n / one / 1e6,
            "thread_speedup": one / med["all"],
            "numpy_seconds": med["numpy"],
            "numpy_mjs_per_s": cycles * n / med["numpy"] / 1e6,
            "speedup_vs_numpy": med["numpy"] / med["all"],
            "hour_seconds": 3600 * 125 / (cycles / med["all"]),
        }
    return out


def bench_memory(n: int) -> dict[str, Any]:
    """Allocations held by a detector after many steps, and the batch's peak beyond its
    output (tracemalloc sees numpy's buffers; the kernel's few scratch rows are not)."""
    out: dict[str, Any] = {}
    cfg = DetectorConfig(update="sliding")
    sig = synthetic(6000, n)
    det = Detector(cfg, n_joints=n)
    for k in range(200):
        det.step(*(s[k] for s in sig))
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    held = []
    for k in range(200, 6000):
        det.step(*(s[k] for s in sig))
        if k % 1000 == 0:
            held.append(tracemalloc.get_traced_memory()[0] - base)
    out["step_held_bytes_every_1000_cycles"] = held
    tracemalloc.stop()
    for minutes in (2.0, 8.0):
        sig = synthetic(int(minutes * 60 * 125), n, seed=2)
        tracemalloc.start()
        s = detect(*sig, cfg)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        size = sum(a.nbytes for a in vars(s).values() if isinstance(a, np.ndarray))
        out[f"detect_{minutes:g}min"] = {
            "output_mb": size / 1e6,
            "peak_mb": peak / 1e6,
            "working_mb": (peak - size) / 1e6,
        }
    return out


def bench_sim(cycles: int, repeats: int = 3) -> dict[str, Any]:
    """`Simulator.step` against the raw physics of the same cycle (`substeps` mj_step on a
    second MjData in lockstep), per scenario (every motion, teleop, idle with a hit every
    second; mounted and standing), `cycles` per scenario over `repeats` seeds, medians
    (`bench.sim.step_vs_raw_table`). Top-level figures: mounted idle (as before); ``worst``:
    the largest ratio of the motions and teleop (the hit scenario is listed, not counted:
    its raw run flies no mallet)."""
    from bench.sim import step_vs_raw_table

    table = step_vs_raw_table(max(1, cycles // repeats), repeats)
    moving = {k: f["ratio"] for k, f in table.items() if not k.endswith("hits")}
    worst = max(moving, key=lambda k: moving[k])
    return {
        **table["mounted/idle"],
        "scenarios": table,
        "worst": worst,
        "worst_ratio": moving[worst],
    }


def _print(report: dict[str, Any]) -> None:
    print(
        f"kernel: {report['kernel']} (compile/cache load {report['compile_s']} s); "
        f"load average {report['load_1min']:.2f} on {os.cpu_count()} cores"
    )
    print(f"{'':26s} {'median':>9s} {'p99':>9s}   vs naive numpy step (same run)")
    for n, modes in report["step"].items():
        for update, f in modes.items():
            nv = f["naive"]
            print(
                f"step {update:7s} n={n:>3s}        {f['median_us']:7.1f}µs {f['p99_us']:7.1f}µs"
                f"   naive {nv['median_us']:7.1f}µs {nv['p99_us']:7.1f}µs  -> "
                f"{f['ratio_median']:.3f}x median, {f['ratio_p99']:.3f}x p99; "
                f"p99/median {f['p99_over_median']:.2f}"
            )
            a = f["alone"]
            print(
                f"     {'':7s}   alone      {a['median_us']:7.1f}µs {a['p99_us']:7.1f}µs"
                f"   (nothing between steps)  p99/median {a['p99_over_median']:.2f}"
            )
    for n, d in report["detect"].items():
        for update in ("block", "sliding"):
            f = d[update]
            print(
                f"detect {update:7s} n={n:>3s}: {f['mjs_per_s']:7.2f} M joint-samples/s "
                f"on {d['threads']} thread(s) "
                f"({f['x_real_time']:6.0f}x real time, an hour in {f['hour_seconds']:5.1f} s; "
                f"1 thread {f['one_thread_mjs_per_s']:5.2f} M/s)"
                f"   numpy path {f['numpy_mjs_per_s']:5.2f} M/s -> {f['speedup_vs_numpy']:.1f}x"
            )
    if "memory" in report:
        mem = report["memory"]
        print(f"step: bytes held after k·1000 cycles {mem['step_held_bytes_every_1000_cycles']}")
        for key, f in mem.items():
            if key.startswith("detect_"):
                print(
                    f"{key}: output {f['output_mb']:.1f} MB, peak {f['peak_mb']:.1f} MB, "
                    f"working {f['working_mb']:.1f} MB"
                )
    if "sim" in report:
        print("Simulator.step vs raw physics of the same cycle (medians over seeds):")
        for key, f in report["sim"]["scenarios"].items():
            print(
                f"  {key:20s} {f['step_median_us']:6.0f}µs vs "
                f"{f['raw_physics_median_us']:6.0f}µs -> {f['ratio']:.3f}x"
                f"   (each seed: {', '.join(map(str, f['ratios']))})"
            )
        sim = report["sim"]
        print(f"  worst (motions, teleop): {sim['worst']} {sim['worst_ratio']:.3f}x")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--cycles", type=int, default=3000, help="streaming cycles per mode")
    ap.add_argument("--minutes", type=float, default=10.0, help="minutes of data for detect")
    ap.add_argument("--joints", type=int, nargs="*", default=[29], help="joint counts")
    ap.add_argument("--repeats", type=int, default=3, help="detect repeats (median)")
    ap.add_argument("--sim", action="store_true", help="also Simulator.step vs raw physics")
    ap.add_argument("--no-memory", action="store_true", help="skip the memory figures")
    ap.add_argument("--json", default=None, metavar="FILE", help="write the figures ('-': stdout)")
    args = ap.parse_args()
    compile_s = _kernel.warm()
    report: dict[str, Any] = {
        "kernel": _kernel.name(),
        "compile_s": None if compile_s is None else round(compile_s, 2),
        "load_1min": os.getloadavg()[0],
        "config": {"window": 20, "hampel_window": 9},
        "step": {str(n): bench_step(args.cycles, n) for n in args.joints},
        "detect": {str(n): bench_detect(args.minutes, n, args.repeats) for n in args.joints},
    }
    if not args.no_memory:
        report["memory"] = bench_memory(args.joints[0])
    if args.sim:
        report["sim"] = bench_sim(args.cycles)
    report["load_1min_end"] = os.getloadavg()[0]
    if args.json == "-":
        json.dump(report, sys.stdout, indent=2)
        print()
        return
    _print(report)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)


if __name__ == "__main__":
    main()
