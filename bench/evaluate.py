"""Offline evaluation throughput: a ten-minute 29-joint recording, as a multiple of real time.

    python -m bench.evaluate [--minutes 10] [--file F.mcap] [--bag] [--repeats 3]

Without `--file`, a real `Session` (simulator, detector, recorder; `--fast`) records
`--minutes` of session time with a hard mallet hit every 20 s, so the file holds
ground truth. Then `read_any` + `evaluate_recording` (batch `detect`, events,
scoring) run `--repeats` times; the median of each stage is reported as seconds
and as a multiple of the recording's duration. `--bag` also writes the same
signals as a ROS 2 bag in MCAP (rosbags' writer) and times evaluating that.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path


def _record(minutes: float, out: Path) -> Path:
    from app.session import Session
    from app.settings import AppSettings

    duration = 60.0 * minutes
    with Session(AppSettings(fast=True, headless=True, policy="monitor", record_dir=out)) as s:
        s.start_recording(sender="bench")
        next_hit = 5.0
        links = ("r_arm_wr_p_link", "l_arm_el_y_link", "head_p_link", "r_arm_sh_p2_link")
        i = 0
        while s.t < duration:
            if s.t >= next_hit and next_hit < duration - 2.0:
                s.hit(links[i % len(links)], intensity="hard", sender="bench")
                next_hit += 20.0
                i += 1
            time.sleep(0.05)
        st = s.stop_recording(sender="bench")
    return out / st["file"]


def _write_bag(rec, out: Path) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    js = "sensor_msgs/msg/JointState"
    JointState = store.types[js]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    names = [j.name for j in rec.joints]
    import numpy as np

    empty = np.zeros(0)
    path = out / "bag"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cs = w.add_connection("/joint_states", js, typestore=store)
        cd = w.add_connection("/joint_commands", js, typestore=store)
        for k in range(rec.n_cycles):
            t = 10**18 + round(rec.t[k] * 1e9)
            h = Header(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="")
            m = JointState(header=h, name=names, position=rec.q[k], velocity=rec.qd[k],
                           effort=rec.tau[k])  # fmt: skip
            w.write(cs, t, store.serialize_cdr(m, js))
            g = JointState(header=h, name=names, position=rec.q_des[k], velocity=empty,
                           effort=empty)  # fmt: skip
            w.write(cd, t, store.serialize_cdr(g, js))
    return next(path.glob("*.mcap"))


def _time(path: Path, repeats: int) -> dict[str, float]:
    from app.evaluate import evaluate_recording
    from recordings.loader import read_any

    reads, evals, detects = [], [], []
    report = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        rec = read_any(path)
        t1 = time.perf_counter()
        report = evaluate_recording(rec)
        t2 = time.perf_counter()
        reads.append(t1 - t0)
        evals.append(t2 - t1)
        detects.append(report["detect_seconds"])
    assert report is not None
    return {
        "duration": report["duration"],
        "cycles": report["cycles"],
        "joints": len(report["joints"]),
        "read": statistics.median(reads),
        "evaluate": statistics.median(evals),
        "detect": statistics.median(detects),
        "events": len(report["events"]),
        "recall": (report["score"] or {}).get("recall"),
    }


def _print(what: str, r: dict[str, float]) -> None:
    d = r["duration"]
    total = r["read"] + r["evaluate"]
    print(
        f"{what}: {d / 60:.1f} min, {r['cycles']} cycles x {r['joints']} joints; "
        f"{r['events']} events, recall {r['recall']}"
    )
    print(
        f"  read {r['read']:.2f} s, detect {r['detect']:.2f} s, evaluate (detect + events + "
        f"score) {r['evaluate']:.2f} s (medians)"
    )
    print(
        f"  throughput: detect {d / r['detect']:.0f}x, evaluate {d / r['evaluate']:.0f}x, "
        f"read + evaluate {d / total:.0f}x real time"
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--file", type=Path, default=None, help="evaluate this file instead")
    p.add_argument("--bag", action="store_true", help="also time a ROS 2 MCAP bag of it")
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    out = Path(tempfile.mkdtemp(prefix="jg-bench-eval-"))
    path = args.file
    if path is None:
        t0 = time.perf_counter()
        path = _record(args.minutes, out)
        print(f"recorded {path} in {time.perf_counter() - t0:.0f} s")
    _print(f"ours ({path.name})", _time(path, args.repeats))
    if args.bag:
        from recordings.loader import read_any

        bag = _write_bag(read_any(path), out)
        _print(f"ROS 2 bag ({bag.name})", _time(bag, args.repeats))


if __name__ == "__main__":
    main()
