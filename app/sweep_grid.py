"""The grid of a settings sweep: a TOML file read, checked whole, and expanded.

    [sweep]            # optional
    base = "paper"     # what every setting starts from: "paper" (DetectorConfig()) or
                       # "simulator" (the simulated robot's default, as `serve` runs it:
                       # sim.robot.detector_calibration(residual=True), mode "either")
    settings = "residual.toml"  # optional: a settings file's [detector] on top of the base
                       # (e.g. calibrated residual thresholds); relative to the grid's folder
    min_recall = 0.9   # the best setting: fewest false alarms/h among those with this recall
    chunk = 8          # settings per task (default: as many as keep every worker busy)

    [detector]         # fixed settings on top of the base (the settings file's table)
    condition1 = "tracking"

    [grid]             # swept settings: each a list of values; every combination runs
    window = [20, 30, 40]
    scale = [[2, 2, 2], [3, 3, 3]]

    [events]           # EventConfig fields (quiet: s that separate two events)
    quiet = 0.3

Every combination is validated by `DetectorConfig` (the one source of truth for options
and their valid values, cost limits included) before any work starts; the error names the
file, the key and the value at fault.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args

__all__ = ["MAX_SETTINGS", "Base", "Grid", "GridError", "Setting", "load_grid"]

Base = Literal["paper", "simulator"]
BASES: tuple[str, ...] = get_args(Base)
MAX_SETTINGS = 10_000  # combinations a grid may name
MAX_VALUES = 256  # values one key may list
MAX_CHUNK = 1000
AUTO_CHUNK_MAX = 32  # settings per task when the sweep chooses (bounds what a retry costs)
_TABLES = ("sweep", "detector", "grid", "events")
_SWEEP_KEYS = ("base", "settings", "min_recall", "chunk")


class GridError(ValueError):
    """A grid file that cannot be swept; the message names the file, key and value."""


@dataclass(frozen=True)
class Setting:
    """One combination: `index` in the grid's order, `swept` the grid's keys and values
    (lists for vectors), `config` every `DetectorConfig` field but `dt` (`to_dict` form)."""

    index: int
    swept: dict[str, Any]
    config: dict[str, Any]


@dataclass(frozen=True)
class Grid:
    """A checked grid: `settings` in order (itertools.product of the keys in file order)."""

    path: str
    base: Base
    fixed: dict[str, Any]
    axes: dict[str, list[Any]]
    events: dict[str, Any]
    min_recall: float
    chunk: int | None  # None: chosen by the sweep (`auto_chunk`)
    settings: tuple[Setting, ...]


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _tupled(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def base_config(base: str) -> Any:
    """The `DetectorConfig` a base names."""
    from detector import DetectorConfig

    if base == "simulator":  # what `serve` runs on the simulated robot, residual included
        from sim.robot import detector_calibration

        return DetectorConfig().replace(**detector_calibration(residual=True))
    return DetectorConfig()


def load_grid(path: str | Path) -> Grid:
    """Read and check `path`; `GridError` naming the problem."""
    from detector import DetectorConfig, EventConfig

    where = f"grid {path}"
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise GridError(f"{where}: not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise GridError(f"{where}: cannot be read: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise GridError(f"{where}: not valid TOML: {e}") from None
    unknown = sorted(set(data) - set(_TABLES))
    if unknown:
        raise GridError(f"{where}: unknown table(s) {', '.join(unknown)} (expected {_TABLES})")
    for t in _TABLES:
        if not isinstance(data.get(t, {}), dict):
            raise GridError(f"{where}: {t} must be a table ([{t}])")
    sweep = data.get("sweep", {})
    bad = sorted(set(sweep) - set(_SWEEP_KEYS))
    if bad:
        raise GridError(f"{where}: [sweep] unknown key(s) {', '.join(bad)}; known: {_SWEEP_KEYS}")
    base = sweep.get("base", "paper")
    if base not in BASES:
        raise GridError(f"{where}: [sweep] base = {_short(base)}: must be one of {BASES}")
    min_recall = sweep.get("min_recall", 0.9)
    if not isinstance(min_recall, int | float) or isinstance(min_recall, bool):
        raise GridError(f"{where}: [sweep] min_recall = {_short(min_recall)}: must be a number")
    if not (math.isfinite(min_recall) and 0 <= min_recall <= 1):
        raise GridError(f"{where}: [sweep] min_recall = {min_recall}: must be in [0, 1]")
    chunk = sweep.get("chunk")
    bad_chunk = not isinstance(chunk, int) or isinstance(chunk, bool) or not 1 <= chunk <= MAX_CHUNK
    if chunk is not None and bad_chunk:
        raise GridError(f"{where}: [sweep] chunk = {_short(chunk)}: must be 1..{MAX_CHUNK}")

    fields = {f.name for f in dataclasses.fields(DetectorConfig)} - {"dt"}
    fixed = {k: _tupled(v) for k, v in data.get("detector", {}).items()}
    if "settings" in sweep:
        fixed = {**_settings_file(where, Path(path).parent, sweep["settings"]), **fixed}
    axes = data.get("grid", {})
    for table, keys in (("detector", fixed), ("grid", axes)):
        bad = sorted(set(keys) - fields)
        if bad:
            raise GridError(
                f"{where}: [{table}] unknown setting(s) {', '.join(bad)}; known: "
                f"{', '.join(sorted(fields))} (dt is each recording's own)"
            )
    base_cfg = base_config(base)
    try:
        start = base_cfg.replace(**fixed)
    except (TypeError, ValueError) as e:
        raise GridError(f"{where}: [detector] {e}") from None
    if not axes:
        raise GridError(f"{where}: [grid] names no setting to sweep")
    total = 1
    for key, values in axes.items():
        if not isinstance(values, list) or not values:
            raise GridError(
                f"{where}: [grid] {key} = {_short(values)}: must be a non-empty list of values"
            )
        if len(values) > MAX_VALUES:
            raise GridError(
                f"{where}: [grid] {key}: at most {MAX_VALUES} values, got {len(values)}"
            )
        total *= len(values)
    if total > MAX_SETTINGS:
        raise GridError(f"{where}: [grid] names {total} combinations; at most {MAX_SETTINGS}")
    events = dict(data.get("events", {}))
    try:
        EventConfig(**events)
    except (TypeError, ValueError) as e:
        raise GridError(f"{where}: [events] {e}") from None

    settings = []
    keys = list(axes)
    failed: list[tuple[int, dict[str, Any], str]] = []
    for i, combo in enumerate(itertools.product(*(axes[k] for k in keys))):
        swept = dict(zip(keys, combo))
        try:
            cfg = start.replace(**{k: _tupled(v) for k, v in swept.items()})
        except (TypeError, ValueError) as e:
            failed.append((i, swept, str(e)))
            continue
        config = cfg.to_dict()
        config.pop("dt")
        settings.append(Setting(i, swept, config))
    if failed:
        raise GridError(f"{where}: [grid] {_first_fault(failed, settings)}")
    return Grid(
        path=str(path),
        base=base,
        fixed={k: list(v) if isinstance(v, tuple) else v for k, v in fixed.items()},
        axes={k: list(v) for k, v in axes.items()},
        events=events,
        min_recall=float(min_recall),
        chunk=chunk,
        settings=tuple(settings),
    )


def _first_fault(failed: list[tuple[int, dict[str, Any], str]], valid: list[Setting]) -> str:
    """What to name for the invalid combinations `failed` (index, swept, error): a value
    that no combination can use (`window = 300: ...`), else the first invalid
    combination (`combination 1 (window = 10, hampel_window = 11): ...`)."""
    usable = {(k, repr(v)) for s in valid for k, v in s.swept.items()}
    for _, swept, error in failed:
        for k, v in swept.items():
            if (k, repr(v)) not in usable:
                return f"{k} = {_short(v)}: {error}"
    i, swept, error = failed[0]
    text = ", ".join(f"{k} = {_short(v)}" for k, v in swept.items())
    return f"combination {i} ({text}): {error}"


def _settings_file(where: str, folder: Path, name: Any) -> dict[str, Any]:
    """The `[detector]` table of the settings file `name` (as `serve --config` reads it)."""
    from app.settings import load_settings

    if not isinstance(name, str) or not name:
        raise GridError(f"{where}: [sweep] settings = {_short(name)}: must be a file name")
    try:
        loaded = load_settings(folder / name, env={})
    except ValueError as e:
        raise GridError(f"{where}: [sweep] settings: {e}") from None
    return {k: _tupled(v) for k, v in loaded.detector.items() if k != "dt"}


def auto_chunk(n_settings: int, n_recordings: int, workers: int) -> int:
    """Settings per task: as many as still leave about 4 tasks per worker (a recording is
    read once per task, so fewer, larger tasks read less), at most `AUTO_CHUNK_MAX`."""
    per_recording = max(1, math.ceil(4 * workers / max(n_recordings, 1)))
    return max(1, min(math.ceil(n_settings / per_recording), AUTO_CHUNK_MAX))


def config_of(config: Mapping[str, Any], dt: float) -> Any:
    """The `DetectorConfig` of a setting's `config` at a recording's control period `dt`."""
    from detector import DetectorConfig

    return DetectorConfig.from_dict({**{k: _tupled(v) for k, v in config.items()}, "dt": dt})
