"""The campaign's offline stage: calibration, scoring every setting, choosing the winner."""

from __future__ import annotations

import json
import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from detector import DetectorConfig
from detector.scoring import RunScore, Summary, summarize

from .quality_runs import MOTIONS, RunSpec
from .quality_score import residual_max, scale_false_alarms, score_file, terms
from .quality_settings import (
    COMMAND_SCALES,
    RESIDUAL_FLOOR,
    RESIDUAL_SAFETY,
    SETTINGS,
    Fitted,
    command_aware,
    residual_config,
    residual_file,
)
from .quality_truth import FA_TARGET_PER_HOUR

#: The targets of issue 7 (per motion: <= 1 false alarm per simulated hour).
TARGET = {
    "fa_per_hour": FA_TARGET_PER_HOUR,
    "hard": 1.0,
    "medium": 0.98,
    "light": 0.90,
    "latency": 0.010,
}


@dataclass
class Results:
    """Everything the report needs."""

    summaries: dict[str, Summary]  # setting -> all reported runs
    by_mount: dict[str, dict[str, Summary]]  # setting -> "mounted"/"standing" -> summary
    runs: dict[str, list[RunScore]]
    configs: dict[str, dict[str, DetectorConfig]]  # setting -> mount -> cfg
    thresholds: dict[str, list[float]]  # mount -> residual thresholds
    command_scale: float
    command_scale_fa: dict[float, int]  # calibration false alarms per candidate scale
    winner: str
    ranking: list[tuple[str, bool, tuple]]
    timings: dict[str, float] = field(default_factory=dict)
    closed_loop: list[dict] = field(default_factory=list)
    paper: dict = field(default_factory=dict)
    sim_minutes: dict[str, float] = field(default_factory=dict)


def _pool(jobs: int):
    return ProcessPoolExecutor(max_workers=jobs) if jobs > 1 else None


def _map(pool, fn, items, *args):
    if pool is None:
        return [fn(i, *args) for i in items]
    futures = [pool.submit(fn, i, *args) for i in items]
    return [f.result() for f in futures]


def calibrate_residual(cal_paths: list[Path], pool) -> dict[str, list[float]]:
    """Per mounting, the residual's per-joint thresholds: `RESIDUAL_SAFETY` × max |r| over
    all the calibration data (floor `RESIDUAL_FLOOR`), the method of `jointguard
    calibrate`: its shipped files (`configs/residual.toml`, `configs/residual-standing.toml`:
    seeds 1-3, 20 s of each motion and 90 s of teleop per seed, their observer settings
    kept) together with the campaign's contact-free calibration runs (seeds < 100)."""
    out: dict[str, np.ndarray] = {}
    for mounted in (True, False):
        key = "mounted" if mounted else "standing"
        out[key] = np.asarray(residual_file(mounted)["residual_threshold"], dtype=float)
        out[f"{key}/servo"] = np.full_like(out[key], RESIDUAL_FLOOR)
    for servo in (False, True):
        tail = "/servo" if servo else ""
        cfgs = {
            m: residual_config(out[("mounted" if m else "standing") + tail], m, servo)
            for m in (True, False)
        }
        for mounted, mx in _map(pool, residual_max, cal_paths, cfgs):
            key = ("mounted" if mounted else "standing") + tail
            out[key] = np.maximum(out[key], np.maximum(RESIDUAL_SAFETY * mx, RESIDUAL_FLOOR))
    return {k: [round(float(v), 4) for v in thr] for k, thr in out.items()}


def fit_command_scale(cal_paths: list[Path], pool) -> tuple[float, dict[float, int]]:
    """The smallest of `COMMAND_SCALES` whose command-aware setting raises no false alarm on
    the contact-free calibration runs (the largest if none is clean); and the false alarms
    of each."""
    fa = {sc: 0 for sc in COMMAND_SCALES}
    for per in _map(pool, scale_false_alarms, cal_paths, command_aware(1.0), COMMAND_SCALES):
        for sc in COMMAND_SCALES:
            fa[sc] += per[sc]
    clean = [sc for sc in COMMAND_SCALES if fa[sc] == 0]
    return (clean[0] if clean else COMMAND_SCALES[-1]), fa


def meets(s: Summary, fa_by_motion: dict[str, float]) -> bool:
    ok = all(fa * 60.0 <= TARGET["fa_per_hour"] for fa in fa_by_motion.values())
    for k in ("hard", "medium", "light"):
        ok &= s.recall.get(k, 0.0) >= TARGET[k]
    return bool(ok and s.latency_median <= TARGET["latency"])


def motion_fa(s: Summary) -> dict[str, float]:
    """False alarms per minute per motion, mounted and standing runs pooled."""
    fa: dict[str, int] = {}
    mins: dict[str, float] = {}
    for g, n in s.fa_by_group.items():
        m = g.split("/")[0]
        fa[m] = fa.get(m, 0) + n
        mins[m] = mins.get(m, 0.0) + s.minutes_by_group[g]
    return {m: fa[m] / mins[m] if mins[m] > 0 else math.nan for m in fa}


def rank(summaries: dict[str, Summary]) -> list[tuple[str, bool, tuple]]:
    """Settings best first: meeting the targets, then fewest false alarms, then the highest
    light / medium recall, then the lowest median latency."""
    rows = []
    for name, s in summaries.items():
        ok = meets(s, motion_fa(s))
        key = (
            not ok,
            s.false_alarms,
            -s.recall.get("light", 0.0),
            -s.recall.get("medium", 0.0),
            s.latency_median if not math.isnan(s.latency_median) else 1e9,
        )
        rows.append((name, ok, key))
    rows.sort(key=lambda r: r[2])
    return rows


def run_campaign(specs: list[RunSpec], paths: list[Path], args) -> Results:
    t0 = time.monotonic()
    timings: dict[str, float] = {}
    report = [p for s, p in zip(specs, paths) if s.role == "report"]
    cal_free = [p for s, p in zip(specs, paths) if s.role == "calibrate" and not s.hits]
    pool = _pool(args.jobs)
    try:
        _map(pool, terms, paths)  # the residual's model terms, once per run (cached)
        timings["terms"] = time.monotonic() - t0
        thresholds = calibrate_residual(cal_free, pool)
        scale, scale_fa = fit_command_scale(cal_free, pool)
        timings["calibration"] = time.monotonic() - t0 - timings["terms"]
        configs: dict[str, dict[str, DetectorConfig]] = {}
        for st in SETTINGS:
            for mount in ("mounted", "standing"):
                cfg = st.build(Fitted.of(thresholds, scale, mount))
                if cfg is not None:
                    configs.setdefault(st.name, {})[mount] = cfg
        t1 = time.monotonic()
        jobs = []
        for s, p in zip(specs, paths):
            if s.role != "report":
                continue
            mount = "mounted" if s.mounted else "standing"
            jobs.append((p, {n: c[mount] for n, c in configs.items() if mount in c}))
        if pool is None:
            scored = [score_file(p, c) for p, c in jobs]
        else:
            futures = [pool.submit(score_file, p, c) for p, c in jobs]
            scored = [f.result() for f in futures]
        timings["scoring"] = time.monotonic() - t1
    finally:
        if pool is not None:
            pool.shutdown()
    runs: dict[str, list[RunScore]] = {n: [] for n in configs}
    mount_runs: dict[str, dict[str, list[RunScore]]] = {n: {} for n in configs}
    for spec, per_setting, _packed in scored:
        mount = "mounted" if spec["mounted"] else "standing"
        for name, rs in per_setting.items():
            runs[name].append(rs)
            mount_runs[name].setdefault(mount, []).append(rs)
    summaries = {n: summarize(r) for n, r in runs.items()}
    by_mount = {n: {m: summarize(r) for m, r in mr.items()} for n, mr in mount_runs.items()}
    ranking = rank(summaries)
    minutes: dict[str, float] = {}
    for s in specs:
        key = f"{s.role}/{'hits' if s.hits else 'free'}"
        minutes[key] = minutes.get(key, 0.0) + s.duration / 60.0
    res = Results(
        summaries=summaries,
        by_mount=by_mount,
        runs=runs,
        configs=configs,
        thresholds=thresholds,
        command_scale=scale,
        command_scale_fa=scale_fa,
        winner=ranking[0][0],
        ranking=ranking,
        timings=timings,
        sim_minutes=minutes,
    )
    _ = report, MOTIONS
    if not args.no_closed_loop:
        from .quality_closed import closed_loop_all

        t2 = time.monotonic()
        res.closed_loop = closed_loop_all(res, args)
        timings["closed_loop"] = time.monotonic() - t2
        t3 = time.monotonic()
        from .quality_paper import PAPER, reproduce

        res.paper = reproduce(res, ("fig2-idle",) if args.quick else tuple(PAPER))
        timings["paper"] = time.monotonic() - t3
    from .quality_report import write_report

    timings["offline_total"] = time.monotonic() - t0
    out = write_report(res, args)
    print(f"report: {out}")
    print(
        json.dumps(
            {"winner": res.winner, "timings_s": {k: round(v, 1) for k, v in timings.items()}}
        )
    )
    return res
