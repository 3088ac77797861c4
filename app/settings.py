"""Application settings: one `AppSettings`, from defaults, a TOML file, the environment and flags.

Precedence, lowest first: the defaults below, the `--config` TOML file, the
`JOINTGUARD_TOKEN` environment variable, command-line flags.

A config file holds three optional tables::

    [app]          # any AppSettings field except `config_file`
    port = 8000
    policy = "hold"

    [detector]     # DetectorConfig fields (shared spec §2-3): window, hampel_window, ...
    window = 20

    [events]       # EventConfig fields, e.g. quiet = 0.3
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

__all__ = ["TOKEN_ENV", "AppSettings", "Policy", "load_settings"]

Policy = Literal["monitor", "hold", "stop"]
POLICIES: tuple[str, ...] = get_args(Policy)
TOKEN_ENV = "JOINTGUARD_TOKEN"


@dataclass(frozen=True)
class AppSettings:
    """Everything `jointguard serve` is configured with (times in s of the session clock)."""

    host: str = "127.0.0.1"
    port: int = 8000  # HTTP API; 0 = any free port (the actual one is printed)
    viser_port: int = 8080  # 3D view; viser moves to the next free port if taken
    headless: bool = False  # no 3D view
    fast: bool = False  # run the control loop as fast as possible instead of in real time
    seed: int = 0
    token: str | None = None  # required by every mutating endpoint when set
    policy: Policy = "hold"  # reaction policy at start
    control_dt: float = 0.008  # s, the control cycle (THORMANG3: 8 ms)
    hold_time: float = 1.0  # s a chain stays held after its last unplanned flag (policy hold)
    match_window: float = 1.0  # s after a hit's first contact in which an event is matched to it
    stream_queue: int = (
        16  # cycles buffered per stream client (0.13 s at 125 Hz), then the oldest go
    )
    health_window: int = 1000  # cycles in the rolling loop-health statistics
    record_dir: Path | None = None  # placeholder: recording arrives with the recordings issue
    config_file: Path | None = None
    detector: Mapping[str, Any] = field(default_factory=dict)  # DetectorConfig overrides
    events: Mapping[str, Any] = field(default_factory=dict)  # EventConfig overrides

    def __post_init__(self) -> None:
        if self.policy not in POLICIES:
            raise ValueError(f"policy: {self.policy!r} is not one of {', '.join(POLICIES)}")
        for name in ("port", "viser_port"):
            value = getattr(self, name)
            if not isinstance(value, int) or not 0 <= value <= 65535:
                raise ValueError(f"{name}: {value!r} is not a port number (0-65535)")
        for name in ("control_dt", "hold_time", "match_window"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name}: must be a positive number of seconds, got {value!r}")
        for name in ("stream_queue", "health_window"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}: must be a positive integer, got {value!r}")
        if self.token is not None and not self.token:
            raise ValueError("token: must not be empty (leave it unset for no token)")

    def replace(self, **changes: Any) -> AppSettings:
        """A validated copy with `changes` applied."""
        return dataclasses.replace(self, **changes)


_FILE_FIELDS = {f.name for f in dataclasses.fields(AppSettings)} - {
    "config_file",
    "detector",
    "events",
}


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise ValueError(f"config file {path}: not found") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"config file {path}: not valid TOML: {e}") from None
    unknown = set(data) - {"app", "detector", "events"}
    if unknown:
        raise ValueError(
            f"config file {path}: unknown table(s) {', '.join(sorted(unknown))} "
            "(expected [app], [detector], [events])"
        )
    app = data.get("app", {})
    bad = set(app) - _FILE_FIELDS
    if bad:
        raise ValueError(f"config file {path}: unknown [app] setting(s) {', '.join(sorted(bad))}")
    out: dict[str, Any] = dict(app)
    if "record_dir" in out:
        out["record_dir"] = Path(out["record_dir"])
    out["detector"] = dict(data.get("detector", {}))
    out["events"] = dict(data.get("events", {}))
    return out


def load_settings(
    config_file: str | Path | None = None,
    env: Mapping[str, str] | None = None,
    **overrides: Any,
) -> AppSettings:
    """Build `AppSettings`: defaults < TOML file < environment < `overrides` (None = not given).

    Raises `ValueError` naming the file, table or setting that is wrong.
    """
    env = os.environ if env is None else env
    values: dict[str, Any] = {}
    if config_file is not None:
        path = Path(config_file)
        values.update(_read_toml(path))
        values["config_file"] = path
    if env.get(TOKEN_ENV):
        values["token"] = env[TOKEN_ENV]
    values.update({k: v for k, v in overrides.items() if v is not None})
    try:
        return AppSettings(**values)
    except TypeError as e:  # an unknown keyword
        raise ValueError(str(e)) from None
