"""Momentum-residual benchmark (run on demand, never in the test suite).

    python -m bench.residual [--cycles N]

Prints median and p99 times (µs) of: the perturbed model's terms for one cycle
(`sim.dynamics.MomentumTerms.step`, mounted and free-standing), the observer's step
(`detector.residual.ResidualObserver`), a whole `Detector.step` in mode "conditions" and
"either" (the residual fused with the paper's conditions), the step with the simulator's
shipped settings (servo-law torque, adaptive limit, grace) on the compiled kernel and on
the numpy path (with their ratio), and `SimSource.next_cycle` without and with the terms
(what the monitor's loop pays). `--rate HZ`: the control rate (the shipped settings as
`serve --rate` uses them). Interleaved per cycle so that
load from other processes hits all alike; reported with the machine's load average.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def _stats(xs: list[float]) -> str:
    a = np.array(xs) * 1e6
    return f"median {np.median(a):7.1f} µs   p99 {np.percentile(a, 99):7.1f} µs"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--cycles", type=int, default=2000)
    ap.add_argument("--rate", type=float, default=125.0, help="control rate, Hz (default 125)")
    args = ap.parse_args()

    from app.rate import control_dt_for_rate
    from app.sources import SimSource
    from detector import Detector, DetectorConfig, _kernel
    from detector.residual import ResidualObserver
    from sim.dynamics import DynamicsModel, MomentumTerms

    n = 29
    thr = tuple([1.0] * n)
    dt = control_dt_for_rate(args.rate, 0.001)
    plain = SimSource(seed=1, control_dt=dt)
    dyn = SimSource(seed=1, control_dt=dt)
    dyn.set_dynamics(True)
    for src in (plain, dyn):
        src.simulator.set_motion("wave")
    free = MomentumTerms(DynamicsModel(mounted=False))
    obs = ResidualObserver(n, 50.0, 1, dt, np.ones(n), np.ones(n), np.ones(n))
    det_c = Detector(DetectorConfig(dt=dt), n)
    det_e = Detector(DetectorConfig(dt=dt, mode="either", residual_threshold=thr), n)
    shipped = DetectorConfig(dt=dt, **dyn.detector_defaults)
    det_s = Detector(shipped, n)
    kernel = _kernel.name()
    _kernel.use("numpy")
    det_sn = Detector(shipped, n)  # keeps the numpy path for life
    _kernel.use(kernel)  # type: ignore[arg-type]
    keys = ("src", "src+terms", "free", "obs", "c", "e", "s", "sn")
    times: dict[str, list[float]] = {k: [] for k in keys}
    base_q = np.array([0, 0, 0.8, 1, 0, 0, 0.0])
    for _ in range(args.cycles):
        t0 = time.perf_counter()
        plain.next_cycle()
        t1 = time.perf_counter()
        c = dyn.next_cycle()
        t2 = time.perf_counter()
        # Outside the timed spans: set_dynamics(True) gives the terms every cycle.
        momentum, beta = c.momentum, c.beta
        if momentum is None or beta is None:
            raise RuntimeError("SimSource with dynamics on gave a cycle without momentum/beta")
        t2f = time.perf_counter()
        free.step(c.q, c.qd, base_q, np.zeros(6), np.zeros((2, 6)), c.q_des)
        t3 = time.perf_counter()
        obs.step(c.tau, momentum, beta, c.q, c.qd, c.q_des)
        t4 = time.perf_counter()
        det_c.step(c.q, c.qd, c.tau, c.q_des)
        t5 = time.perf_counter()
        det_e.step(c.q, c.qd, c.tau, c.q_des, momentum=c.momentum, beta=c.beta)
        t6 = time.perf_counter()
        det_s.step(c.q, c.qd, c.tau, c.q_des, momentum=c.momentum, beta=c.beta)
        t7 = time.perf_counter()
        det_sn.step(c.q, c.qd, c.tau, c.q_des, momentum=c.momentum, beta=c.beta)
        t8 = time.perf_counter()
        spans = (t1 - t0, t2 - t1, t3 - t2f, t4 - t3, t5 - t4, t6 - t5, t7 - t6, t8 - t7)
        for key, span in zip(times, spans, strict=True):
            times[key].append(span)
    print(
        f"{args.cycles} cycles at {args.rate:g} Hz, 29 joints, kernel {kernel}, "
        f"load average {os.getloadavg()[0]:.1f}"
    )
    print(f"SimSource.next_cycle               {_stats(times['src'])}")
    print(f"SimSource.next_cycle + terms       {_stats(times['src+terms'])}")
    extra = np.median(times["src+terms"]) - np.median(times["src"])
    print(f"  -> terms cost in the loop        median {extra * 1e6:7.1f} µs")
    print(f"MomentumTerms.step (free-standing) {_stats(times['free'])}")
    print(f"ResidualObserver.step (gate on)    {_stats(times['obs'])}")
    print(f"Detector.step mode=conditions      {_stats(times['c'])}")
    print(f"Detector.step mode=either          {_stats(times['e'])}")
    print(f"Detector.step shipped, {kernel:<6}      {_stats(times['s'])}")
    print(f"Detector.step shipped, numpy path  {_stats(times['sn'])}")
    ratio = np.median(times["s"]) / np.median(times["sn"])
    print(f"  -> shipped step {kernel} / numpy   {ratio:.2f}x (medians)")


if __name__ == "__main__":
    main()
