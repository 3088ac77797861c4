"""One task of a sweep, as a worker runs it: a recording × a chunk of settings.

The worker opens the recording by its path itself (nothing but the path and the settings
travels from the driver), runs the batch detector (`app.evaluate`'s, so a sweep and
`jointguard evaluate` agree) for each setting, and scores the flags with
`detector.scoring` against the recording's `/hits` (`app.evaluate.hit_truths`). What comes
back is small: one `RunScore` per setting (labelled recordings) or the count of event
onsets (unlabelled ones). A recording that cannot be read comes back as an error naming
it; it is not retried (it would fail again).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["SettingScore", "Task", "TaskResult", "run_task"]


@dataclass(frozen=True)
class Task:
    """`recording`: its index in the sweep, `path` where workers read it; `settings`:
    (setting index, `Setting.config`) pairs; `events`: EventConfig fields (quiet)."""

    task_id: int
    recording: int
    path: str
    settings: tuple[tuple[int, Mapping[str, Any]], ...]
    events: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class SettingScore:
    """One setting over one recording. `run`: a `detector.scoring.RunScore` when the
    recording holds hits, else None; `onsets`: events the flags open (any recording);
    `flagged_cycles`: cycles with any flag."""

    setting: int
    run: Any
    onsets: int
    flagged_cycles: int


@dataclass(frozen=True)
class TaskResult:
    """What a task returns. `error` (naming the file) when the recording could not be
    read or scored; `duration` s and `cycles` of the recording; `labelled`: it holds hits."""

    task_id: int
    recording: int
    path: str
    error: str | None = None
    duration: float = 0.0
    cycles: int = 0
    labelled: bool = False
    hits: int = 0
    scores: tuple[SettingScore, ...] = ()
    cpu_seconds: float = 0.0  # the worker's CPU time on this task (reading and detecting)

    @property
    def ok(self) -> bool:
        return self.error is None


# The last recording this process read (and its residual terms): tasks of one recording
# that land on the same worker read it once.
_CACHE: dict[str, Any] = {}


def is_url(path: str) -> bool:
    """A URL (`s3://bucket/x.mcap`, `file:///...`) rather than a path: read with fsspec."""
    return "://" in path


def _recording(path: str) -> Any:
    """The recording at `path` (a path or a URL), from the cache when it has not changed."""
    from recordings.loader import read_any

    if is_url(path):
        fs, where = _fs(path)
        try:
            info = fs.info(where)
        except (OSError, ValueError) as e:  # FileNotFoundError, a bad bucket, ...
            raise ValueError(f"{path}: cannot be read: {e}") from None
        stamp = info.get("mtime", info.get("LastModified", info.get("ETag", "")))
        key = f"{path}:{info.get('size')}:{stamp}"
    else:
        p = Path(path)
        st = p.stat()
        key = f"{p.resolve()}:{st.st_mtime_ns}:{st.st_size}"
    if _CACHE.get("key") != key:
        _CACHE.clear()
        rec = _read_url(path) if is_url(path) else read_any(path)
        _CACHE.update(key=key, rec=rec, terms=None)
    return _CACHE["rec"]


def _fs(url: str) -> Any:
    try:
        import fsspec
    except ImportError:
        raise ValueError(
            f"{url}: reading a URL needs fsspec (pip install 'jointguard[cluster]')"
        ) from None
    try:
        return fsspec.core.url_to_fs(url)
    except (ImportError, ValueError) as e:  # e.g. s3:// without s3fs installed
        raise ValueError(f"{url}: {e}") from None


def _read_url(url: str) -> Any:
    """Copy the object to a local temporary file (the readers need a seekable file, a ROS 2
    bag its directory) and read it there; errors name the URL."""
    import shutil
    import tempfile
    from urllib.parse import urlparse

    from recordings.loader import read_any

    fs, where = _fs(url)
    suffix = Path(urlparse(url).path).suffix or ".mcap"
    with tempfile.TemporaryDirectory(prefix="jointguard-sweep-") as d:
        local = Path(d) / f"recording{suffix}"
        try:
            with fs.open(where, "rb") as src, local.open("wb") as dst:
                shutil.copyfileobj(src, dst, 1 << 20)
        except (OSError, ValueError) as e:
            raise ValueError(f"{url}: cannot be fetched: {e}") from None
        try:
            return read_any(local)
        except ValueError as e:  # RecordingError names the temporary copy
            raise ValueError(f"{url}: {str(e).replace(str(local), '').lstrip(': ')}") from None


def _terms(rec: Any, cfg: Any) -> Any:
    from app.evaluate import residual_terms

    if _CACHE.get("terms") is None:
        _CACHE["terms"] = residual_terms(rec, cfg)
    return _CACHE["terms"]


def run_task(task: Task) -> TaskResult:
    """Run `task` (in a worker process, or a Dask worker)."""
    cpu = time.process_time()
    res = _run(task)
    return dataclasses.replace(res, cpu_seconds=time.process_time() - cpu)


def _run(task: Task) -> TaskResult:
    from app.evaluate import detect_recording, hit_truths, scored_truths
    from app.sweep_grid import config_of
    from detector.scoring import ScoringConfig, event_onsets, score_run

    try:
        rec = _recording(task.path)
    except (OSError, ValueError) as e:  # RecordingError is a ValueError naming the file
        text = str(e) if task.path in str(e) else f"{task.path}: {e}"
        return TaskResult(task.task_id, task.recording, task.path, error=text)
    quiet = float(task.events.get("quiet", 0.3))
    truths = hit_truths(rec)
    labelled = bool(rec.hits)
    dt = float(rec.settings.get("dt", rec.dt))
    scores = []
    try:
        for index, config in task.settings:
            cfg = config_of(config, dt)
            terms = _terms(rec, cfg) if cfg.uses_residual else None
            flags = detect_recording(rec, cfg, terms).collision
            any_flag = np.asarray(flags.any(axis=1), dtype=bool)
            run = None
            if labelled:
                scored, _ = scored_truths(rec, truths, cfg.window)
                run = score_run(rec.t, flags, rec.joint_ids, scored, ScoringConfig(quiet=quiet))
            onsets = int(event_onsets(rec.t, any_flag, quiet).size)
            scores.append(SettingScore(index, run, onsets, int(any_flag.sum())))
    except ValueError as e:  # e.g. a residual mode on a recording without a model
        return TaskResult(task.task_id, task.recording, task.path, error=f"{task.path}: {e}")
    return TaskResult(
        task.task_id,
        task.recording,
        task.path,
        duration=float(rec.n_cycles * dt),
        cycles=rec.n_cycles,
        labelled=labelled,
        hits=len(truths),
        scores=tuple(scores),
    )
