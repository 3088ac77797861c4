"""Where a sweep's tasks run: a local process pool (the default) or a Dask cluster.

Both hand every `TaskResult` to `on_done` as it arrives and return them all; the order
they arrive in does not matter (the report sorts them). A task whose worker dies is run
again: in the local pool the broken pool is replaced and every unfinished task resubmitted
(`MAX_ATTEMPTS` runs each at most); on Dask the scheduler reschedules the lost worker's
tasks itself (its `allowed-failures`), and a task that raises is retried `RETRIES` times.
A recording that cannot be read is not an exception: its task returns the error.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TextIO

from app.sweep_task import Task, TaskResult, run_task

__all__ = ["MAX_ATTEMPTS", "Progress", "run_dask", "run_local"]

log = logging.getLogger("jointguard.sweep")

MAX_ATTEMPTS = 3  # runs of one task at most (a lost worker or an unexpected error)
RETRIES = MAX_ATTEMPTS - 1
OnDone = Callable[[TaskResult], None]


class Progress:
    """Tasks done/total, rate (tasks/s and recording-hours × settings per minute) and ETA,
    on one line of `out` (stderr), redrawn at most every 0.2 s."""

    def __init__(self, total: int, on: bool, out: TextIO | None = None) -> None:
        self.total, self.on, self.out = total, on, out or sys.stderr
        self.done = 0
        self.work = 0.0  # recording-hours × settings done
        self.start = time.perf_counter()
        self._drawn = 0.0

    def __call__(self, result: TaskResult) -> None:
        self.done += 1
        self.work += result.duration / 3600.0 * len(result.scores)
        now = time.perf_counter()
        if self.on and (now - self._drawn >= 0.2 or self.done == self.total):
            self._drawn = now
            self.out.write(f"\r{self.line()}\x1b[K")
            self.out.flush()

    def line(self) -> str:
        took = max(time.perf_counter() - self.start, 1e-9)
        rate = self.done / took
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        eta_text = "—" if eta == float("inf") else f"{eta:.0f} s"
        return (
            f"sweep: {self.done}/{self.total} tasks ({self.done / max(self.total, 1):.0%}), "
            f"{rate:.2f} tasks/s, {self.work / took * 60:.2f} recording-h × settings/min, "
            f"ETA {eta_text}"
        )

    def finish(self) -> None:
        if self.on:
            self.out.write(f"\r{self.line()}\x1b[K\n")
            self.out.flush()


def _failed(task: Task, why: str) -> TaskResult:
    return TaskResult(task.task_id, task.recording, task.path, error=f"{task.path}: {why}")


def run_local(
    tasks: Sequence[Task], workers: int, on_done: OnDone, pool_factory: Any = None
) -> tuple[list[TaskResult], int]:
    """Run `tasks` on a pool of `workers` processes; (results, tasks resubmitted)."""
    make = pool_factory or (lambda: ProcessPoolExecutor(max_workers=workers))
    attempts = {t.task_id: 0 for t in tasks}
    pending = {t.task_id: t for t in tasks}
    results: list[TaskResult] = []
    resubmitted = 0
    while pending:
        pool = make()
        futures: dict[Future[TaskResult], Task] = {}
        for t in pending.values():
            attempts[t.task_id] += 1
            futures[pool.submit(run_task, t)] = t
        broken = False
        try:
            while futures and not broken:
                done, _ = wait(futures, return_when=FIRST_COMPLETED)
                for fut in done:
                    t = futures.pop(fut)
                    try:
                        res = fut.result()
                    except BrokenProcessPool:
                        broken = True  # a worker died: this task and the others run again
                        continue
                    except Exception as e:  # a bug or a resource error in the worker
                        log.warning("task %d (%s) failed: %s", t.task_id, t.path, e)
                        if attempts[t.task_id] < MAX_ATTEMPTS:
                            continue  # stays pending: the next round runs it again
                        res = _failed(t, f"failed {MAX_ATTEMPTS} times: {type(e).__name__}: {e}")
                    del pending[t.task_id]
                    results.append(res)
                    on_done(res)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        if broken:
            log.warning("a sweep worker died; %d unfinished task(s) run again", len(pending))
        for tid in [tid for tid in pending if attempts[tid] >= MAX_ATTEMPTS]:
            res = _failed(pending.pop(tid), f"its worker died {MAX_ATTEMPTS} times")
            results.append(res)
            on_done(res)
        resubmitted += len(pending)
    return results, resubmitted


#: The address schemes of Dask's communication layer that `--cluster` takes.
DASK_SCHEMES = ("tcp", "tls", "inproc", "ws", "wss")


def run_dask(
    tasks: Sequence[Task], address: str, on_done: OnDone, client: Any = None
) -> tuple[list[TaskResult], int]:
    """Run `tasks` on the Dask scheduler at `address` (or an open `client`); (results,
    workers the scheduler had at the start)."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise RuntimeError(
            "--cluster needs Dask distributed: pip install 'jointguard[cluster]'"
        ) from None
    own = client is None
    if client is None:
        scheme = address.split("://", 1)[0] if "://" in address else "tcp"
        if scheme not in DASK_SCHEMES:
            # Refused before a Client exists: a half-built one that fails in its constructor
            # deadlocks later, when the garbage collector closes it.
            raise RuntimeError(
                f"--cluster {address}: not a Dask scheduler address (tcp://HOST:PORT); "
                f"schemes: {', '.join(DASK_SCHEMES)}"
            )
        try:
            client = Client(address, timeout="10s")
        except ValueError as e:  # not an address Dask knows (ray://... is not supported)
            raise RuntimeError(
                f"--cluster {address}: not a Dask scheduler address (tcp://HOST:PORT): {e}"
            ) from None
        except (OSError, TimeoutError) as e:
            raise RuntimeError(f"--cluster {address}: cannot reach the scheduler: {e}") from None
    try:
        n_workers = len(client.scheduler_info().get("workers", {}))
        stamp = f"{os.getpid()}-{time.time_ns()}"
        futures = {
            client.submit(
                run_task, t, key=f"jointguard-sweep-{stamp}-{t.task_id}", retries=RETRIES
            ): t
            for t in tasks
        }
        results: list[TaskResult] = []
        for fut in as_completed(futures):
            t = futures[fut]
            try:
                res = fut.result()
            except Exception as e:  # KilledWorker (lost too often) or failed every retry
                res = _failed(t, f"failed on the cluster: {type(e).__name__}: {e}")
            results.append(res)
            on_done(res)
        return results, n_workers
    finally:
        if own:
            client.close()
