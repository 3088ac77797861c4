"""Detector benchmark (run on demand, never in the test suite).

    python -m bench.detector [--cycles N] [--minutes M]

Prints, for 29 joints, window=20, hampel_window=9: median and p99 time of one
streaming `step` in each update mode; the same for a straightforward numpy
detector that recomputes the whole window every cycle (the comparison), with
the ratio; and `detect` throughput on `--minutes` of 125 Hz data for 29, 100
and 300 joints. Steps of the two streaming detectors are interleaved so that
load from other processes hits both alike.
"""

from __future__ import annotations

import argparse
import time
from typing import cast

import numpy as np

from detector import Detector, DetectorConfig, detect
from detector.hampel import MAD_SCALE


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


def _stats(us: list[float]) -> tuple[float, float]:
    a = np.asarray(us)
    return float(np.median(a)), float(np.percentile(a, 99))


def bench_step(cycles: int, n: int = 29) -> None:
    sig = synthetic(cycles, n)
    for update in ("block", "sliding"):
        cfg = DetectorConfig(update=update)
        det, naive = Detector(cfg, n_joints=n), NaiveSliding(cfg.replace(update="sliding"), n)
        ours, theirs = [], []
        agree = 0
        for k in range(cycles):
            row = [s[k] for s in sig]
            t0 = time.perf_counter()
            out = det.step(*row)
            t1 = time.perf_counter()
            ref = naive.step(*row)
            t2 = time.perf_counter()
            if k >= 2 * cfg.window:
                ours.append((t1 - t0) * 1e6)
                theirs.append((t2 - t1) * 1e6)
                agree += update == "sliding" and bool((out.collision == ref).all())
        (om, op), (nm, np99) = _stats(ours), _stats(theirs)
        print(f"step {update:7s} n={n}: median {om:7.1f} us  p99 {op:7.1f} us")
        if update == "sliding":
            print(
                f"step naive   n={n}: median {nm:7.1f} us  p99 {np99:7.1f} us"
                f"   -> sliding step is {nm / om:.2f}x faster (median), {np99 / op:.2f}x (p99);"
                f" flags agree on {agree}/{len(ours)} cycles"
            )


def bench_detect(minutes: float) -> None:
    cycles = int(minutes * 60 * 125)
    for n in (29, 100, 300):
        sig = synthetic(cycles, n, seed=1)
        for update in ("block", "sliding"):
            cfg = DetectorConfig(update=update)
            t0 = time.perf_counter()
            detect(*sig, cfg)
            dt = time.perf_counter() - t0
            print(
                f"detect {update:7s} n={n:3d}: {cycles} cycles in {dt:6.2f} s = "
                f"{cycles * n / dt / 1e6:6.2f} M joint-samples/s "
                f"({cycles / 125 / dt:6.1f}x real time)"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--cycles", type=int, default=3000, help="streaming cycles per mode")
    ap.add_argument("--minutes", type=float, default=10.0, help="minutes of data for detect")
    ap.add_argument("--joints", type=int, nargs="*", default=[29, 100, 300])
    args = ap.parse_args()
    for n in args.joints:
        bench_step(args.cycles, n)
    bench_detect(args.minutes)


if __name__ == "__main__":
    main()
