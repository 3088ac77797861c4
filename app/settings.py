"""Application settings: one `AppSettings`, from defaults, a TOML file, the environment and flags.

Precedence, lowest first: the defaults below, the `--config` TOML file, the
environment (`JOINTGUARD_TOKEN`, `JOINTGUARD_TOKEN_FILE`), command-line flags.

A config file holds three optional tables::

    [app]          # any AppSettings field except `config_file`
    port = 8000
    policy = "hold"

    [detector]     # DetectorConfig fields (shared spec §2-3): window, hampel_window, ...
    window = 20

    [events]       # EventConfig fields, e.g. quiet = 0.3

Every error names the file, the table and the key at fault.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

__all__ = [
    "TOKEN_ENV",
    "TOKEN_FILE_ENV",
    "AppSettings",
    "Policy",
    "load_settings",
    "read_token_file",
]

Policy = Literal["monitor", "hold", "stop", "retract"]
POLICIES: tuple[str, ...] = get_args(Policy)
TOKEN_ENV = "JOINTGUARD_TOKEN"
TOKEN_FILE_ENV = "JOINTGUARD_TOKEN_FILE"
MAX_TOKEN = 4096  # bytes of a token file read at the most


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
    stream_queue: int = 16  # cycles buffered per stream client (0.13 s at 125 Hz), then oldest go
    stream_clients: int = 32  # WebSocket stream clients at once (more are refused: HTTP 503)
    health_window: int = 1000  # cycles in the rolling loop-health statistics
    allow_hosts: tuple[str, ...] = ()  # Host names accepted besides loopback (and `host`)
    record: bool = False  # record from the start (--record); start/stop also via the API
    record_dir: Path | None = None  # where recordings are written (None: sessions/)
    config_file: Path | None = None
    detector: Mapping[str, Any] = field(default_factory=dict)  # DetectorConfig overrides
    events: Mapping[str, Any] = field(default_factory=dict)  # EventConfig overrides

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            _check_type(f.name, getattr(self, f.name), _HINTS[f.name])
        if self.policy not in POLICIES:
            raise ValueError(f"policy: {self.policy!r} is not one of {', '.join(POLICIES)}")
        for name in ("port", "viser_port"):
            value = getattr(self, name)
            if not 0 <= value <= 65535:
                raise ValueError(f"{name}: {value!r} is not a port number (0-65535)")
        for name in ("control_dt", "hold_time", "match_window"):
            value = getattr(self, name)
            if not math.isfinite(value) or not 0 < value <= 3600:
                raise ValueError(f"{name}: must be a positive number of seconds, got {value!r}")
        for name, top in (
            ("stream_queue", 4096),
            ("stream_clients", 1024),
            ("health_window", 100_000),
        ):
            value = getattr(self, name)
            if not 1 <= value <= top:
                raise ValueError(f"{name}: must be an integer from 1 to {top}, got {value!r}")
        if self.token is not None and not self.token.strip():
            raise ValueError("token: must not be empty (leave it unset for no token)")

    def replace(self, **changes: Any) -> AppSettings:
        """A validated copy with `changes` applied."""
        return dataclasses.replace(self, **changes)


_HINTS = typing.get_type_hints(AppSettings)


def _check_type(name: str, value: Any, hint: Any) -> None:
    """Strict: no bool for an int, no string for a number, no number for a string."""
    options = get_args(hint) if typing.get_origin(hint) in (typing.Union, _UnionType) else (hint,)
    for tp in options:
        if tp is type(None) and value is None:
            return
        base = typing.get_origin(tp) or tp
        if base is Literal:
            base = str
        if base is float and isinstance(value, int | float) and not isinstance(value, bool):
            return
        if base is int and isinstance(value, int) and not isinstance(value, bool):
            return
        if base is tuple and isinstance(value, tuple) and all(isinstance(v, str) for v in value):
            return
        if base is Mapping and isinstance(value, Mapping):
            return
        if base in (str, bool, Path) and isinstance(value, base):
            return
    expected = " or ".join(_type_name(t) for t in options)
    raise ValueError(f"{name}: must be {expected}, got {type(value).__name__} {_short(value)}")


_UnionType = type(int | None)


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(map(repr, get_args(tp)))
    if tp is type(None):
        return "unset"
    if origin is tuple:
        return "a list of strings"
    return {int: "an integer", float: "a number", str: "a string", bool: "true or false"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


_FILE_FIELDS = {f.name for f in dataclasses.fields(AppSettings)} - {
    "config_file",
    "detector",
    "events",
}
_TABLES = ("app", "detector", "events")


def settings_toml(tables: Mapping[str, Mapping[str, Any]], header: str = "") -> str:
    """A settings file that `serve --config` (and `evaluate --config`) read: `header` as
    `#` lines, then each non-empty table (`detector`, `events`, ...) of TOML values; a
    None value is written as a comment (unset)."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    for name, values in tables.items():
        if not values:
            continue
        if lines:
            lines.append("")
        lines.append(f"[{name}]")
        for k, v in values.items():
            lines.append(f"{k} = {_toml_value(v)}" if v is not None else f"# {k}: unset")
    return "\n".join(lines) + "\n"


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


def _read_toml(path: Path) -> dict[str, Any]:
    where = f"config file {path}"
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise ValueError(f"{where}: not found") from None
    except IsADirectoryError:
        raise ValueError(f"{where}: is a directory, not a TOML file") from None
    except PermissionError:
        raise ValueError(f"{where}: cannot be read (permission denied)") from None
    except UnicodeDecodeError:
        raise ValueError(f"{where}: is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{where}: not valid TOML: {e}") from None
    unknown = set(data) - set(_TABLES)
    if unknown:
        raise ValueError(
            f"{where}: unknown table(s) {', '.join(sorted(unknown))} "
            "(expected [app], [detector], [events])"
        )
    for table in _TABLES:
        if table in data and not isinstance(data[table], dict):
            raise ValueError(f"{where}: {table} must be a table ([{table}]), not a value")
    app = data.get("app", {})
    bad = set(app) - _FILE_FIELDS
    if bad:
        raise ValueError(f"{where}: [app] unknown setting(s) {', '.join(sorted(bad))}")
    out: dict[str, Any] = dict(app)
    if isinstance(out.get("record_dir"), str):
        out["record_dir"] = Path(out["record_dir"])
    if isinstance(out.get("allow_hosts"), list):
        out["allow_hosts"] = tuple(out["allow_hosts"])
    try:
        AppSettings(**out)
    except ValueError as e:
        raise ValueError(f"{where}: [app] {e}") from None
    out["detector"] = _checked(where, "detector", data.get("detector", {}))
    out["events"] = _checked(where, "events", data.get("events", {}))
    return out


def _checked(where: str, table: str, values: dict[str, Any]) -> dict[str, Any]:
    """The [detector] or [events] table, validated by the package that owns it."""
    from detector import DetectorConfig, EventConfig

    cls = DetectorConfig if table == "detector" else EventConfig
    known = {f.name for f in dataclasses.fields(cls)}
    bad = set(values) - known
    if bad:
        raise ValueError(
            f"{where}: [{table}] unknown setting(s) {', '.join(sorted(bad))}; "
            f"known: {', '.join(sorted(known))}"
        )
    converted: dict[str, Any] = {
        k: tuple(v) if isinstance(v, list) else v for k, v in values.items()
    }
    try:
        cls(**converted)
    except (ValueError, TypeError) as e:
        raise ValueError(f"{where}: [{table}] {e}") from None
    return converted


def read_token_file(path: str | Path) -> str:
    """The token in `path` (surrounding white space stripped), or a ValueError naming it."""
    p = Path(path)
    try:
        with p.open("rb") as f:
            raw = f.read(MAX_TOKEN + 1)
    except OSError as e:
        raise ValueError(f"token file {p}: cannot be read ({e.strerror or e})") from None
    if len(raw) > MAX_TOKEN:
        raise ValueError(f"token file {p}: longer than {MAX_TOKEN} bytes")
    try:
        token = raw.decode().strip()
    except UnicodeDecodeError:
        raise ValueError(f"token file {p}: is not UTF-8 text") from None
    if not token:
        raise ValueError(f"token file {p}: is empty")
    return token


def load_settings(
    config_file: str | Path | None = None,
    env: Mapping[str, str] | None = None,
    *,
    token_file: str | Path | None = None,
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
    if env.get(TOKEN_FILE_ENV):
        values["token"] = read_token_file(env[TOKEN_FILE_ENV])
    if env.get(TOKEN_ENV):
        values["token"] = env[TOKEN_ENV]
    if token_file is not None:
        values["token"] = read_token_file(token_file)
    values.update({k: v for k, v in overrides.items() if v is not None})
    try:
        return AppSettings(**values)
    except TypeError as e:  # an unknown keyword
        raise ValueError(str(e)) from None
