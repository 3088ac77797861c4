"""`jointguard sweep FILES_OR_DIRS --grid grid.toml [--json OUT] [--report DIR]`: every
setting of a grid over every recording of an archive, on local cores or a Dask cluster.

The grid (`app.sweep_grid`) is checked whole before any work starts. The work is split by
(recording, chunk of settings) into `app.sweep_task.Task`s that workers run on their own
(they open the recordings by path: a path every worker can read); `app.sweep_engine` runs
them, on a local process pool or a Dask scheduler (`--cluster tcp://HOST:PORT`), with
progress on stderr; `app.sweep_report` turns the results into metrics per setting (the
quality campaign's, `detector.scoring`), the Pareto front and the best setting. `--report
DIR` writes `report.md`, `pareto.png` and `best.toml` (a settings file for `serve
--config`); `--json OUT` the whole result (schema: docs/spec/interfaces.md).

Exit code 0; 2 when the grid is refused (nothing runs) or a recording could not be read
(named on stderr and in the JSON; the others are still swept and reported).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from app.outputs import check_output_file, write_text_atomic

__all__ = ["REPORT_VERSION", "add_sweep_arguments", "find_recordings", "make_tasks", "run_sweep"]

REPORT_VERSION = 1
MAX_RECORDINGS = 100_000
CLUSTER_WORKERS_GUESS = 16  # workers assumed for the automatic chunk size on --cluster
_SUFFIXES = (".mcap", ".bag", ".db3")


def add_sweep_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("inputs", nargs="+", metavar="FILE_OR_DIR",
                   help="recordings (.mcap, robot bags), directories of them, or URLs "
                   "the workers can read (fsspec: file://, s3://, ...)")  # fmt: skip
    p.add_argument("--grid", type=Path, required=True, metavar="FILE", help="the grid TOML")
    p.add_argument("--json", type=Path, default=None, metavar="OUT", help="write results here")
    p.add_argument("--report", type=Path, default=None, metavar="DIR",
                   help="write report.md, pareto.png and best.toml here")  # fmt: skip
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: every core)")  # fmt: skip
    p.add_argument(
        "--cluster",
        default=None,
        metavar="ADDRESS",
        help="a Dask scheduler, tcp://HOST:PORT (pip install 'jointguard[cluster]')",
    )
    p.add_argument("--chunk", type=int, default=None, metavar="N",
                   help="settings per task (default: the grid's, else about 4 tasks per "
                   "worker)")  # fmt: skip
    p.add_argument("--progress", action="store_true",
                   help="show progress even when stderr is not a terminal")  # fmt: skip


def find_recordings(inputs: Sequence[str | Path]) -> list[str]:
    """Files as given (absolute), URLs as given (workers read them with fsspec);
    directories searched (sorted) for .mcap/.bag/.db3 files and ROS 2 bag directories (a
    `metadata.yaml`, one recording). Paths are taken as they are (`run_sweep` refuses a
    local one that does not exist; a URL that does not, its task names)."""
    from app.sweep_task import is_url

    out: list[Path | str] = []
    for given in inputs:
        if is_url(str(given)):
            out.append(str(given))
            continue
        p = Path(given)
        if not p.is_dir() or (p / "metadata.yaml").exists():
            out.append(p)
            continue
        for q in sorted(p.rglob("*")):
            if any(part.startswith(".") for part in q.relative_to(p).parts):
                continue  # hidden: e.g. a file `simulate` is still writing
            if any(parent in out for parent in q.parents):
                continue  # inside a ROS 2 bag directory already listed
            if q.is_dir() and (q / "metadata.yaml").exists():
                out.append(q)
            elif (
                q.is_file() and q.suffix in _SUFFIXES and not (q.parent / "metadata.yaml").exists()
            ):
                out.append(q)
        if len(out) > MAX_RECORDINGS:
            break
    return [p if isinstance(p, str) else str(p.absolute()) for p in out[:MAX_RECORDINGS]]


def make_tasks(grid: Any, paths: Sequence[str], chunk: int) -> list[Any]:
    """(recording, settings chunk) tasks, recording-major (a worker's consecutive tasks
    tend to share a recording, which it then reads once)."""
    from app.sweep_task import Task

    settings = [(s.index, s.config) for s in grid.settings]
    chunks = [tuple(settings[i : i + chunk]) for i in range(0, len(settings), chunk)]
    tasks: list[Task] = []
    for r, path in enumerate(paths):
        for c in chunks:
            tasks.append(Task(len(tasks), r, path, c, grid.events))
    return tasks


def run_sweep(args: argparse.Namespace) -> int:
    """The `sweep` command; returns the exit code."""
    from app.sweep_engine import Progress, run_dask, run_local
    from app.sweep_grid import MAX_CHUNK, GridError, auto_chunk, load_grid
    from app.sweep_task import is_url
    from detector.segments import cores

    def fail(text: str) -> int:
        print(f"jointguard sweep: {text}", file=sys.stderr)
        return 2

    try:
        grid = load_grid(args.grid)
    except GridError as e:
        return fail(f"{e}; nothing was run")
    if args.chunk is not None and not 1 <= args.chunk <= MAX_CHUNK:
        return fail(f"--chunk must be 1..{MAX_CHUNK}, got {args.chunk}")
    workers = args.workers if args.workers is not None else cores()
    if args.cluster is None and not 1 <= workers <= 1024:
        return fail(f"--workers must be 1..1024, got {workers}")
    try:
        if args.json is not None:
            check_output_file(args.json)
        if args.report is not None and args.report.exists() and not args.report.is_dir():
            raise ValueError(f"--report {args.report}: not a directory")
    except ValueError as e:
        return fail(f"{e}; nothing was run")
    gone = [str(g) for g in args.inputs if not is_url(str(g)) and not Path(g).exists()]
    if gone:
        return fail(f"no such file or directory: {', '.join(gone)}; nothing was run")
    paths = find_recordings(args.inputs)
    if not paths:
        return fail("no recordings found in " + ", ".join(map(str, args.inputs)))
    # On a cluster the sweep does not know its size before it connects: assume a few machines.
    busy = workers if args.cluster is None else CLUSTER_WORKERS_GUESS
    chunk = args.chunk or grid.chunk or auto_chunk(len(grid.settings), len(paths), busy)
    tasks = make_tasks(grid, paths, chunk)
    progress = Progress(len(tasks), bool(args.progress or sys.stderr.isatty()))
    t0 = time.perf_counter()
    try:
        if args.cluster is not None:
            results, n_workers = run_dask(tasks, args.cluster, progress)
            engine, resubmitted = "dask", None
        else:
            results, resubmitted = run_local(tasks, min(workers, len(tasks)), progress)
            engine, n_workers = "local", workers
    except RuntimeError as e:
        return fail(str(e))
    progress.finish()
    doc = build_document(grid, paths, results)
    doc["run"] = {
        "engine": engine,
        "workers": n_workers,
        "tasks": len(tasks),
        "chunk": chunk,
        "resubmitted": resubmitted,
        "seconds": time.perf_counter() - t0,
        "worker_cpu_seconds": sum(r.cpu_seconds for r in results),
    }
    for r in doc["recordings"]:
        if not r["ok"]:
            print(f"jointguard sweep: {r['error']}", file=sys.stderr)
    _print_summary(doc, sys.stdout)
    if args.json is not None:
        write_text_atomic(args.json, json.dumps(doc, indent=1, allow_nan=False) + "\n")
    if args.report is not None:
        write_report(grid, doc, args.report)
    return 2 if doc["failed"] else 0


def build_document(grid: Any, paths: Sequence[str], results: Sequence[Any]) -> dict[str, Any]:
    """The JSON document (without `run`): recordings, settings with metrics, best."""
    from app.sweep_report import aggregate, best_setting

    by_rec: dict[int, Any] = {}
    for res in sorted(results, key=lambda r: r.task_id):  # the first error of a file wins
        if res.recording not in by_rec or (not res.ok and by_rec[res.recording].ok):
            by_rec[res.recording] = res
    bad = {i for i, res in by_rec.items() if not res.ok}
    recs = []
    for i, p in enumerate(paths):
        res = by_rec[i]
        recs.append({"file": str(p), "ok": res.ok, "error": res.error, "duration": res.duration,
                     "cycles": res.cycles, "labelled": res.labelled, "hits": res.hits})  # fmt: skip
    rows = aggregate(grid, [r for r in results if r.recording not in bad])
    best, why = best_setting(rows, grid.min_recall)
    return {
        "version": REPORT_VERSION,
        "grid": grid.path,
        "base": grid.base,
        "fixed": grid.fixed,
        "swept": list(grid.axes),
        "events": grid.events,
        "min_recall": grid.min_recall,
        "recordings": recs,
        "failed": len(bad),
        "settings": rows,
        "best": {"index": best, "why": why},
    }


def write_report(grid: Any, doc: dict[str, Any], out: Path) -> None:
    """report.md, pareto.png (if matplotlib is there) and best.toml in `out`; best.toml
    is read back by `app.settings.load_settings` (what `serve --config` runs)."""
    from app.settings import load_settings
    from app.sweep_report import markdown, plot, settings_toml

    out.mkdir(parents=True, exist_ok=True)
    rows, best = doc["settings"], doc["best"]["index"]
    why_not = plot(rows, best, out / "pareto.png")
    if why_not:
        print(f"jointguard sweep: pareto.png not written: {why_not}", file=sys.stderr)
    write_text_atomic(out / "report.md", markdown(grid, rows, doc))
    if best is None:
        return
    row = rows[best]
    header = (
        f"Written by `jointguard sweep` (grid {grid.path}, setting {best}): {doc['best']['why']}.\n"
        f"recall {_g(row['recall'])}, false alarms/h {_g(row['false_alarms_per_hour'])}, "
        f"median latency {_g(row['latency_median'])} s.\n  jointguard serve --config THIS_FILE\n"
    )
    path = out / "best.toml"
    write_text_atomic(path, settings_toml(row, grid.events, header))
    load_settings(path, env={})  # refuses (ValueError) a file serve would not take


def _print_summary(doc: dict[str, Any], out: Any) -> None:
    n_ok = sum(r["ok"] for r in doc["recordings"])
    print(f"{len(doc['settings'])} setting(s) × {n_ok} recording(s)", file=out)
    for r in doc["settings"]:
        if r["pareto"] or r["index"] == doc["best"]["index"]:
            tag = "best " if r["index"] == doc["best"]["index"] else "front"
            print(
                f"  {tag} {r['index']}: {r['swept']} recall {_g(r['recall'])}, "
                f"FA/h {_g(r['false_alarms_per_hour'])}, flags/h {_g(r['flags_per_hour'])}",
                file=out,
            )
    if doc["best"]["index"] is None:
        print(f"  best: none ({doc['best']['why']})", file=out)


def _g(x: Any) -> str:
    return "—" if x is None else f"{x:.4g}"


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="jointguard sweep")
    add_sweep_arguments(p)
    return run_sweep(p.parse_args(argv))
