"""Recording cost: a ten-minute (session time) 29-joint session recorded to MCAP.

    python -m bench.recording [--minutes 10] [--out DIR]

A real `Session` (simulator, detector, recorder) runs `--fast`; the writer
thread's CPU time is read from the thread itself (`time.thread_time`). Reports
the writer's CPU time per cycle, the loop thread's cost of handing a cycle over
(median and p99 of `Recorder.on_cycle`), cycles dropped, and MB per minute of
session time. Reading the file back (`read_recording`) is timed too.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=10.0, help="session time to record")
    p.add_argument("--out", type=Path, default=None, help="directory (default: a temp dir)")
    args = p.parse_args()

    from app.session import Session
    from app.settings import AppSettings
    from recordings import read_recording

    out = args.out or Path(tempfile.mkdtemp(prefix="jg-bench-"))
    s = Session(AppSettings(fast=True, headless=True, record_dir=out))
    hand_over: list[float] = []
    on_cycle = s.recorder.on_cycle

    def timed(cycle: Any) -> None:
        t0 = time.perf_counter()
        on_cycle(cycle)
        hand_over.append(time.perf_counter() - t0)

    s.recorder.on_cycle = timed  # type: ignore[method-assign]
    duration = 60.0 * args.minutes
    wall0 = time.perf_counter()
    with s:
        s.start_recording(sender="bench")
        writer = s.recorder._last
        if writer is None:
            raise RuntimeError("start_recording did not open a writer")
        while s.t < duration:
            time.sleep(0.5)
        st = s.stop_recording(sender="bench")
    wall = time.perf_counter() - wall0
    path = out / st["file"]
    size = path.stat().st_size
    t0 = time.perf_counter()
    rec = read_recording(path)
    read_s = time.perf_counter() - t0
    h = np.array(hand_over) * 1e6
    minutes = st["duration"] / 60.0
    print(f"recorded {st['duration']:.1f} s of session time ({st['cycles']} cycles, 29 joints) "
          f"in {wall:.1f} s wall (--fast)")  # fmt: skip
    print(f"file: {path} — {size / 1e6:.1f} MB, {size / 1e6 / minutes:.2f} MB per minute")
    print(f"writer thread CPU: {writer.cpu_time:.1f} s, {1e6 * writer.cpu_time / st['cycles']:.0f} "
          "µs per cycle")  # fmt: skip
    print(f"loop hand-over (on_cycle): median {np.median(h):.2f} µs, p99 "
          f"{np.percentile(h, 99):.2f} µs")  # fmt: skip
    print(f"dropped: {st['dropped']}")
    print(f"read back: {rec.n_cycles} cycles in {read_s:.2f} s "
          f"({st['duration'] / read_s:.0f}x real time)")  # fmt: skip


if __name__ == "__main__":
    main()
