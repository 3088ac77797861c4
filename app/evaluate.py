"""`jointguard evaluate FILE... [--config FILE] [--json OUT]`: the detector over recordings,
offline, as fast as possible.

Each file (ours, or a robot bag) is read into a `Recording`, the batch
`detector.detect` runs over all its cycles at once, `detector.EventTracker`
turns the flags into events, and where the file holds `/hits` ground truth the
events are scored with `detector.scoring` (the quality campaign's metrics:
recall, latency, false alarms). Settings: the recording's own (the paper's
preset for a bag), overridden by the `[detector]` / `[events]` tables of
`--config` (the same TOML as `serve --config`).

Exit code 0; 2 when a file could not be read (it is named on stderr and in the
JSON, and the other files are still evaluated) or `--config` is wrong. The JSON
report's schema is in docs/spec/interfaces.md ("jointguard evaluate").
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from app.replay import add_bag_arguments

__all__ = [
    "REPORT_VERSION",
    "add_evaluate_arguments",
    "evaluate_recording",
    "hit_truths",
    "run_evaluate",
    "score_recording",
]

REPORT_VERSION = 1

log = logging.getLogger("jointguard.evaluate")


def add_evaluate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "files", type=Path, nargs="+", metavar="FILE", help="recordings (.mcap) or robot bags"
    )
    p.add_argument(
        "--config", type=Path, default=None, metavar="FILE", help="settings TOML ([detector])"
    )
    p.add_argument("--json", type=Path, default=None, metavar="OUT", help="write the report here")
    p.add_argument(
        "--progress",
        action="store_true",
        help="show the progress bar even when stderr is not a terminal",
    )
    add_bag_arguments(p)


# -- one recording -----------------------------------------------------------------------------


def _detector_config(rec: Any, overrides: Mapping[str, Any]) -> Any:
    """The recording's settings (with its `dt`) under the `--config` overrides."""
    from detector import DetectorConfig

    base = dict(rec.settings)
    base.setdefault("dt", rec.dt)
    known = {f for f in DetectorConfig().to_dict()}
    unknown = sorted(set(base) - known)
    base = {k: v for k, v in base.items() if k in known}  # a newer file's extra settings
    try:
        cfg = DetectorConfig().replace(**{**base, **dict(overrides)})
    except (TypeError, ValueError) as e:
        raise ValueError(f"detector settings: {e}") from None
    return cfg, unknown


def hit_truths(recording: Any) -> list[Any]:
    """The `detector.scoring.HitTruth` of each hit of `recording` that made contact.

    Every such hit counts as observable (a recording does not say); its load path comes
    from the THORMANG3 joint table (standing robots: plus both legs), and is every joint
    for another robot. Shared with `jointguard sweep` (one source of truth)."""
    from detector.scoring import HitTruth

    ids = recording.joint_ids
    standing = not bool(recording.metadata.get("sim", {}).get("mounted", True))
    truths: list[HitTruth] = []
    for h in recording.hits:
        if h.get("t_contact") is None:
            continue
        link = str(h.get("link", ""))
        load_path, proximal = frozenset(ids), None
        if recording.robot == "THORMANG3":
            from sim.robot import load_path_ids, proximal_joint_id

            try:
                load_path, proximal = load_path_ids(link, standing), proximal_joint_id(link)
            except ValueError:  # a link the table does not know: any joint counts
                pass
        truths.append(
            HitTruth(
                hit_id=int(h.get("hit_id", len(truths) + 1)),
                t_contact=float(h["t_contact"]),
                intensity=hit_intensity(h, recording.robot),
                observable=True,
                load_path=load_path,
                proximal=proximal,
                link=link,
            )
        )
    return truths


def hit_intensity(hit: Mapping[str, Any], robot: str = "THORMANG3") -> str:
    """A hit's intensity label: the one it names, else (our simulator's hits record the
    mallet's speed or the pulse's impulse, not the preset) the preset of `sim.INTENSITY_SPEED`
    / `sim.INTENSITY_IMPULSE` it matches, else its mode ("mallet", "pulse") or "hit"."""
    if hit.get("intensity"):
        return str(hit["intensity"])
    if robot == "THORMANG3":
        from sim import intensity_of

        preset = intensity_of(hit)
        if preset is not None:
            return preset
    return str(hit.get("mode") or "hit")


def scored_truths(recording: Any, truths: list[Any], ready_from: int) -> tuple[list[Any], int]:
    """The `truths` a detector started on the file's first row can be scored on: contact
    at or after cycle `ready_from` (its window filled; a hit before it cannot be flagged,
    however good the detector), and how many came before."""
    n = len(recording.t)
    if n == 0:
        return [], len(truths)
    t_ready = float(recording.t[min(max(ready_from, 0), n - 1)])
    scored = [h for h in truths if h.t_contact >= t_ready]
    return scored, len(truths) - len(scored)


def score_recording(
    recording: Any, flags: np.ndarray, quiet: float = 0.3, ready_from: int = 0
) -> dict[str, Any] | None:
    """Recall, latency and false alarms of `flags` `(T, n)` against the recording's hits
    (`detector.scoring`, the quality campaign's metrics; truths from `hit_truths`) that
    came after cycle `ready_from` (`scored_truths`), or None without ground truth."""
    from detector.scoring import ScoringConfig, score_run, summarize

    if not recording.hits:
        return None
    ids = recording.joint_ids
    truths, early = scored_truths(recording, hit_truths(recording), ready_from)
    run = score_run(recording.t, flags, ids, truths, ScoringConfig(quiet=quiet))
    summary = _finite(summarize([run]).to_dict())
    per_hit = [
        {
            "hit_id": r.truth.hit_id,
            "link": r.truth.link,
            "t_contact": r.truth.t_contact,
            "detected": r.detected,
            "latency": r.latency,
            "flagged": list(r.flagged_ids),
        }
        for r in run.hits
    ]
    return {
        "hits": len(truths),
        "before_ready": early,
        "missed_mallets": len(recording.hits) - len(truths) - early,
        "detected": sum(r.detected for r in run.hits),
        "recall": (sum(r.detected for r in run.hits) / len(truths)) if truths else None,
        "latency_median": summary["latency_median"],
        "latency_p95": summary["latency_p95"],
        "false_alarms": run.false_alarms,
        "false_alarm_times": list(run.false_alarm_times),
        "false_alarms_per_minute": summary["false_alarms_per_minute"],
        "per_hit": per_hit,
        "summary": summary,
    }


def _finite(value: Any) -> Any:
    """NaN/inf → None, recursively (JSON has no non-finite numbers)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, float | np.floating) and not math.isfinite(value):
        return None
    if isinstance(value, np.generic):
        return value.item()
    return value


def _events(rec: Any, series: Any, options: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Flags → events (`EventTracker`), each joint with its name; times on the file's clock."""
    from detector import EventConfig, EventTracker

    tracker = EventTracker(EventConfig(**options), joint_ids=rec.joint_ids)
    t, flags, cond, res = rec.t, series.collision, series.conditions, series.residual_flag
    none = np.zeros(flags.shape[1], dtype=bool)
    # Only the cycles that flag, and the quiet cycle that closes an open event, change
    # anything: the tracker sees exactly those, at the times the step loop would.
    last = -1  # the last cycle fed
    for k in [*np.flatnonzero(flags.any(axis=1)), len(t)]:
        ev = tracker.open_event
        if ev is not None:
            j = max(_closing_cycle(t, ev.t_last, tracker.cfg.quiet), last + 1)
            if j < k:
                tracker.update(float(t[j]), none, cond[j], res[j])
        if k < len(t):
            tracker.update(float(t[k]), flags[k], cond[k], res[k])
            last = k
    names = {j.id: j.name for j in rec.joints}
    out = []
    for ev in tracker.events:
        d = ev.to_dict()
        for j in d["joints"]:
            j["name"] = names.get(j["id"], str(j["id"]))
        out.append(d)
    return out


@dataclass(frozen=True)
class _Flags:
    collision: np.ndarray  # (T, n) bool
    conditions: np.ndarray  # (T, n, 3) bool
    residual_flag: np.ndarray  # (T, n) bool


def _detect(rec: Any, cfg: Any, terms: tuple[np.ndarray, np.ndarray] | None = None) -> _Flags:
    """The batch detector over the whole file. With the recorded window and block updates
    it restarts where the recorded detector's blocks began (as a replay does), so the
    recorded flags come back exactly once it is ready. `terms`: the residual's
    (`_residual_terms`), when the caller has them already (a sweep: once per file)."""
    from detector import detect
    from recordings.replay import phase_row

    cuts = [0, rec.n_cycles]
    row = phase_row(rec)
    if row > 0 and cfg.update == "block" and cfg.window == rec.settings.get("window"):
        cuts.insert(1, row)
    if terms is None and cfg.uses_residual:
        terms = _residual_terms(rec, cfg)
    if not cfg.uses_residual:
        terms = None
    parts = [
        detect(
            rec.q[a:b],
            rec.qd[a:b],
            rec.tau[a:b],
            rec.q_des[a:b],
            cfg,
            rec.joint_ids,
            momentum=None if terms is None else terms[0][a:b],
            beta=None if terms is None else terms[1][a:b],
        )
        for a, b in itertools.pairwise(cuts)
    ]
    return _Flags(
        np.concatenate([p.collision for p in parts]),
        np.concatenate([p.conditions for p in parts]),
        np.concatenate([p.residual_flag for p in parts]),
    )


def _residual_terms(rec: Any, cfg: Any) -> tuple[np.ndarray, np.ndarray]:
    """The momentum residual's terms `(p, beta)` `(T, n)` of a recording of the mounted
    simulated THORMANG3, from its recorded q, qd and q_des on the perturbed model (as the
    live monitor computes them). Other robots have no model here, and a free-standing
    recording holds no base velocity or sole forces: a clear error for both."""
    from sim.dynamics import offline_terms
    from sim.robot import JOINTS

    if rec.joint_ids != [j.id for j in JOINTS]:
        raise ValueError(
            f"mode {cfg.mode!r} needs a dynamic model of the robot; this recording's joints "
            "are not the simulated THORMANG3's: evaluate the signal modes (mode = conditions)"
        )
    if not rec.metadata.get("sim", {}).get("mounted", True):
        raise ValueError(
            f"mode {cfg.mode!r} on the free-standing robot needs its base state and sole "
            "forces, which recordings do not hold: evaluate the signal modes"
        )
    return offline_terms({"q": rec.q, "qd": rec.qd, "q_des": rec.q_des}, mounted=True, dt=cfg.dt)


def _closing_cycle(t: np.ndarray, t_last: float, quiet: float) -> int:
    """The first cycle at which `t - t_last >= quiet` (as the tracker computes it)."""
    j = int(np.searchsorted(t, t_last + quiet))
    while j > 0 and t[j - 1] - t_last >= quiet:
        j -= 1
    while j < len(t) and t[j] - t_last < quiet:
        j += 1
    return j


def evaluate_recording(
    rec: Any,
    detector: Mapping[str, Any] | None = None,
    events: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The report of one `Recording` (the `files[]` object of the JSON)."""
    cfg, unknown = _detector_config(rec, detector or {})
    notes = list(rec.notes)
    if unknown:
        notes.append(f"settings this version does not know, ignored: {', '.join(unknown)}")
    t0 = time.perf_counter()
    series = _detect(rec, cfg)
    detect_s = time.perf_counter() - t0
    options = dict(events or {})
    evs = _events(rec, series, options)
    recorded = None
    if rec.flags is not None:
        from recordings.replay import comparable_from

        start = comparable_from(rec, cfg)
        same = (series.collision == rec.flags).all(axis=1)[start:]
        recorded = {
            "events": len(rec.events),
            "flagged_cycles": int(rec.flags.any(axis=1).sum()),
            "compared_from_cycle": start,
            "cycles_differing": int((~same).sum()),
            "identical": bool(same.all()),
        }
    return _finite(
        {
            "file": rec.path,
            "ok": True,
            "robot": rec.robot,
            "format": rec.metadata.get("source", "jointguard"),
            "cycles": rec.n_cycles,
            "duration": rec.duration,
            "dt": cfg.dt,
            "complete": rec.complete,
            "t0_ns": rec.metadata.get("t0_ns"),  # a bag: its first state stamp (t = 0)
            "notes": notes,
            "settings": cfg.to_dict(),
            "joints": [{"id": j.id, "name": j.name} for j in rec.joints],
            "flagged_cycles": int(series.collision.any(axis=1).sum()),
            "events": evs,
            "recorded": recorded,
            "score": score_recording(
                rec, series.collision, options.get("quiet", 0.3), ready_from=cfg.window
            ),
            "detect_seconds": detect_s,
        }
    )


#: For `jointguard sweep` (app/sweep_task.py): the same detection and settings as here.
detect_recording = _detect
residual_terms = _residual_terms
detector_config = _detector_config


# -- the command -------------------------------------------------------------------------------


class _Bar:
    """A one-line progress bar on stderr (only when it is a terminal, or forced)."""

    def __init__(self, label: str, on: bool, out: TextIO | None = None) -> None:
        self.label, self.on, self.out = label, on, out or sys.stderr
        self._last = -1.0

    def __call__(self, done: int, total: int) -> None:
        if not self.on or total <= 0:
            return
        frac = min(done / total, 1.0)
        if frac - self._last < 0.01 and frac < 1.0:
            return
        self._last = frac
        filled = int(frac * 30)
        self.out.write(f"\r{self.label} [{'#' * filled}{'.' * (30 - filled)}] {frac:4.0%}")
        self.out.flush()

    def done(self, text: str) -> None:
        if self.on:
            self.out.write(f"\r{self.label}: {text}\x1b[K\n")
            self.out.flush()


def _print_report(report: Mapping[str, Any], out: TextIO) -> None:
    if not report["ok"]:
        return
    print(
        f"{report['file']}: {report['robot']}, {report['cycles']} cycles, "
        f"{report['duration']:.2f} s, {len(report['events'])} event(s)",
        file=out,
    )
    for note in report["notes"]:
        print(f"  note: {note}", file=out)
    for ev in report["events"]:
        joints = ", ".join(f"{j['id']} {j['name']} @ {j['t_first']:.3f}" for j in ev["joints"])
        print(f"  event {ev['event_id']} at {ev['t_start']:.3f} s: {joints}", file=out)
    rec = report["recorded"]
    if rec is not None:
        same = "identical" if rec["identical"] else f"{rec['cycles_differing']} cycles differ"
        start = rec["compared_from_cycle"]
        since = f" from cycle {start} (a fresh detector is not ready before)" if start else ""
        print(f"  flags vs recorded: {same}{since}", file=out)
    s = report["score"]
    if s is not None:
        lat = s["latency_median"]
        lat_text = "—" if lat is None else f"{lat * 1e3:.0f} ms"
        recall = "—" if s["recall"] is None else f"{s['recall']:.0%}"
        early = s.get("before_ready", 0)
        unscored = f" ({early} more before the detector was ready: not scored)" if early else ""
        print(
            f"  hits {s['hits']}{unscored}: recall {recall}, median latency {lat_text}, "
            f"false alarms {s['false_alarms']}",
            file=out,
        )


def run_evaluate(args: argparse.Namespace) -> int:
    """The `evaluate` command; returns the exit code."""
    from app.outputs import check_output_file, write_text_atomic
    from app.settings import load_settings
    from recordings.bags import BagConfig
    from recordings.loader import read_any

    try:
        settings = load_settings(args.config, env={}) if args.config else None
        if args.json is not None:
            check_output_file(args.json)
    except ValueError as e:
        print(f"jointguard evaluate: {e}", file=sys.stderr)
        return 2
    detector = dict(settings.detector) if settings else {}
    events = dict(settings.events) if settings else {}
    bag = BagConfig(args.state_topic, args.desired_topic)
    show = bool(args.progress or sys.stderr.isatty())
    reports: list[dict[str, Any]] = []
    failed = 0
    for path in args.files:
        bar = _Bar(f"reading {path.name}", show)
        try:
            rec = read_any(path, bag, progress=bar)
            bar.label = f"detecting {path.name}"
            bar(0, 1)
            report = evaluate_recording(rec, detector, events)
            bar.done(f"{report['cycles']} cycles in {report['detect_seconds']:.2f} s")
        except Exception as e:  # RecordingError names the file; others get it here
            bar.done("failed")
            if not isinstance(e, ValueError):  # not the input's fault: say what broke
                log.exception("evaluating %s failed", path)
                e = RuntimeError(f"{type(e).__name__}: {e}")
            text = str(e) if str(path) in str(e) else f"{path}: {e}"
            print(f"jointguard evaluate: {text}", file=sys.stderr)
            reports.append({"file": str(path), "ok": False, "error": text})
            failed += 1
            continue
        reports.append(report)
        _print_report(report, sys.stdout)
    document = {
        "version": REPORT_VERSION,
        "config": str(args.config) if args.config else None,
        "files": reports,
        "failed": failed,
    }
    if args.json is not None:
        try:
            write_text_atomic(args.json, json.dumps(document, indent=1, allow_nan=False) + "\n")
        except OSError as e:
            print(f"jointguard evaluate: {args.json}: {e.strerror or e}", file=sys.stderr)
            return 2
    return 2 if failed else 0


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="jointguard evaluate")
    add_evaluate_arguments(p)
    return run_evaluate(p.parse_args(argv))
