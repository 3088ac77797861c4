"""Sweep throughput: recording-hours × settings per minute, with 1 and 2 workers.

    python -m bench.sweep [--minutes 4] [--settings 8] [--chunk N] [--repeats 1] [--dask]

An archive of `--minutes` of simulated sessions (`jointguard simulate`, 1-minute files, 6
hits a minute; cached under .cache/sweep-bench/) is swept with a grid of `--settings`
settings (scale × fusion × update on the simulator's default) on the local process pool
with 1 and then 2 workers (`--dask`: also on a Dask LocalCluster of 1 and 2 worker
processes). For each, the median wall time of `--repeats` runs, the throughput and the
scaling 2 vs 1 worker are printed, with the workers' CPU time (throughput per CPU-minute:
what the code costs, whatever else the machine runs; the wall figures depend on the load,
printed beside them). The results of every run must agree bit for bit.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path
from typing import Any

CACHE = Path(__file__).resolve().parent.parent / ".cache" / "sweep-bench"
SCALES = ([1.5] * 3, [2.0] * 3, [3.0] * 3, [4.0] * 3, [5.0] * 3, [6.0] * 3, [8.0] * 3)


def _archive(minutes: float) -> Path:
    from app.simulate import main as simulate

    d = CACHE / f"m{minutes:g}"
    if not (d / "done").exists():
        argv = ["--minutes", str(minutes), "--hits-per-minute", "6", "--seed", "11", str(d)]
        assert simulate(argv) == 0
        (d / "done").write_text("")
    return d


def _grid(n: int, path: Path) -> Path:
    scales = [list(s) for s in SCALES]
    k = max(1, -(-n // 4))
    path.write_text(
        # The conditions part of the simulator's default (the residual's model terms would
        # be most of the work: this measures the sweep engine and the batch detector).
        '[sweep]\nbase = "simulator"\nmin_recall = 0.9\n[detector]\nmode = "conditions"\n'
        "[grid]\n"
        f"scale = {json.dumps(scales[:k])}\n"
        'fusion = ["majority", "all"]\nupdate = ["sliding", "block"]\n'
    )
    return path


def _warm() -> None:
    """A worker's start-up, kept out of the timing: imports, and the detector's compiled
    kernel loaded (or compiled) once per process by a first tiny `detect`."""
    import numpy as np

    import app.sweep_task  # noqa: F401
    from detector import DetectorConfig, detect

    z = np.zeros((40, 2))
    detect(z, z, z, z, DetectorConfig())


def _run(
    grid: Any, paths: list[str], chunk: int | None, workers: int, dask: bool
) -> tuple[float, float, Any]:
    from concurrent.futures import ProcessPoolExecutor

    from app.sweep import build_document, make_tasks
    from app.sweep_engine import run_dask, run_local
    from app.sweep_grid import auto_chunk

    tasks = make_tasks(grid, paths, chunk or auto_chunk(len(grid.settings), len(paths), workers))
    if dask:
        from distributed import Client, LocalCluster

        with (
            LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
            ) as c,
            Client(c) as client,
        ):
            client.run(_warm)
            t0 = time.perf_counter()  # the cluster's start-up is not the sweep's
            results, _ = run_dask(tasks, c.scheduler_address, lambda r: None, client=client)
            took = time.perf_counter() - t0
    else:
        pool = ProcessPoolExecutor(max_workers=workers, initializer=_warm)
        list(pool.map(time.sleep, [2.0] * workers))  # every worker started and warm
        t0 = time.perf_counter()
        results, _ = run_local(tasks, workers, lambda r: None, pool_factory=lambda: pool)
        took = time.perf_counter() - t0
    doc = build_document(grid, paths, results)
    assert doc["failed"] == 0, doc["recordings"]
    return took, sum(r.cpu_seconds for r in results), doc["settings"]


def main() -> None:
    p = argparse.ArgumentParser(prog="python -m bench.sweep")
    p.add_argument("--minutes", type=float, default=4.0)
    p.add_argument("--settings", type=int, default=8)
    p.add_argument("--chunk", type=int, default=None, help="default: the sweep's own choice")
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--dask", action="store_true", help="also on a Dask LocalCluster")
    args = p.parse_args()
    from app.sweep import find_recordings
    from app.sweep_grid import load_grid

    CACHE.mkdir(parents=True, exist_ok=True)
    paths = find_recordings([_archive(args.minutes)])
    grid = load_grid(_grid(args.settings, CACHE / "grid.toml"))
    work = args.minutes / 60.0 * len(grid.settings)  # recording-hours × settings
    print(f"{len(paths)} recording(s), {args.minutes:g} min, {len(grid.settings)} settings, "
          f"chunk {args.chunk or 'auto'}: {work:.3g} recording-h × settings per sweep")  # fmt: skip
    reference = None
    for engine in ["local", "dask"] if args.dask else ["local"]:
        rates = {}
        for workers in (1, 2):
            times, cpus = [], []
            for _ in range(args.repeats):
                took, cpu, rows = _run(grid, paths, args.chunk, workers, engine == "dask")
                reference = rows if reference is None else reference
                assert rows == reference, "results differ between runs"
                times.append(took)
                cpus.append(cpu)
            t, c = statistics.median(times), statistics.median(cpus)
            rates[workers] = work / (t / 60.0)
            print(f"{engine:5s} {workers} worker(s): {t:6.1f} s median of {len(times)}, "
                  f"{rates[workers]:6.2f} recording-h × settings/min; workers' CPU {c:.1f} s "
                  f"({work / (c / 60.0):.2f} per CPU-minute)")  # fmt: skip
        print(f"{engine:5s} scaling 2 vs 1 worker: {rates[2] / rates[1]:.2f}× "
              f"(load average now {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")  # fmt: skip


if __name__ == "__main__":
    main()
