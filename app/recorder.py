"""The session's recorder: a `Sink` that writes the session to MCAP files while it records.

On the loop thread it only hands references over (`on_cycle`, `on_operator`:
one attribute read and a `deque.append` while recording, nothing otherwise);
`recordings.writer.RecordingWriter` encodes and writes from its own thread.
`start` and `stop` are applied by the loop as the session's "recording" command
(so the operator log shows them), which makes a file begin and end exactly at
cycle boundaries. One file per recording, named by UTC start time, in
`directory` (the `--record DIR`, default `sessions/`).
"""

from __future__ import annotations

import dataclasses
import logging
import re
import threading
import time
from collections.abc import Callable, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from app.errors import InvalidInput, NotAvailable
from recordings import schemas as S
from recordings.writer import RecordingWriter, SessionInfo, WriterConfig

__all__ = ["DEFAULT_RECORD_DIR", "MAX_LISTED", "Recorder", "check_name", "describe_session"]

log = logging.getLogger(__name__)

DEFAULT_RECORD_DIR = Path("sessions")
MAX_LISTED = 500  # recordings listed at most (newest first)
STOP_WAIT = 15.0  # s a stop waits for the writer to finish the file
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,199}\.mcap")


def check_name(name: str) -> str:
    """A recording's file name: a plain `*.mcap` name, no directory part (422 otherwise)."""
    if not isinstance(name, str) or not _NAME.fullmatch(name) or ".." in name:
        raise InvalidInput(
            "name",
            f"{str(name)[:80]!r} is not a recording name (a plain file name ending in .mcap, "
            "letters, digits, '.', '_' and '-' only)",
        )
    return name


class Recorder:
    """Records a session to `directory`.

    `describe` gives what does not change during a session (robot, joints, model and
    its MJCF): called once, from `prepare` on the caller's thread. `settings` gives the
    complete settings in force: called at each `start` on the loop thread, so a file
    says exactly what its first cycle ran with.
    """

    def __init__(
        self,
        directory: Path,
        describe: Callable[[], SessionInfo],
        settings: Callable[[], Mapping[str, Any]],
        events: Callable[[], Any] | None = None,
        hits: Callable[[], Any] | None = None,
        cfg: WriterConfig | None = None,
        state: Callable[[], Mapping[str, Any]] | None = None,
        contacts: Callable[[], Any] | None = None,
    ) -> None:
        self.directory = Path(directory)
        self._contacts = contacts  # GET /api/contacts (obstacles), the /contacts topic
        self._state = state  # more `session` metadata taken at the start's cycle boundary
        self.cfg = cfg or WriterConfig()
        self._describe, self._settings = describe, settings
        self._static: SessionInfo | None = None
        self._events, self._hits = events, hits
        self._writer: RecordingWriter | None = None  # the one cycles go to
        self._last: RecordingWriter | None = None  # the latest, still finishing or done
        self._lock = threading.Lock()
        self._last_stamp = ""
        self._seq = 0
        # name → (mtime ns, size, duration, complete): each file's summary is read once
        self._summaries: dict[str, tuple[int, int, float | None, bool]] = {}

    # -- Sink (loop thread) -----------------------------------------------------------------

    def on_cycle(self, cycle: Any) -> None:
        w = self._writer
        if w is not None:
            w.push(cycle)

    def on_operator(self, action: Any) -> None:
        w = self._writer
        if w is not None:
            w.push_operator(action)

    def close(self) -> None:
        """Finish the file being written (waits for the writer thread)."""
        w, self._writer = self._writer, None
        for x in {id(v): v for v in (w, self._last) if v is not None}.values():
            x.close(STOP_WAIT)

    # -- control ----------------------------------------------------------------------------

    @property
    def recording(self) -> bool:
        return self._writer is not None

    def prepare(self) -> None:
        """Make sure the directory exists (on the caller's thread, never the loop's).
        `NotAvailable` (the server's setting, not the request's) naming it otherwise."""
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise NotAvailable(
                f"the recording directory {self.directory} cannot be used: "
                f"{e.strerror or e} (set it with `serve --record DIR`)"
            ) from None

    def start(self) -> dict[str, Any]:
        """Begin a new file (loop thread). `NotAvailable` while one is being recorded."""
        if self._writer is not None:
            raise NotAvailable(f"already recording to {self._writer.name}; stop it first")
        path = self.directory / self._file_name()
        static = self._static or self._describe()
        extra = {**static.extra, **(self._state() if self._state else {})}
        info = dataclasses.replace(static, settings=dict(self._settings()), extra=extra)
        w = RecordingWriter(
            path, info, self.cfg, events=self._events, hits=self._hits, contacts=self._contacts
        )
        w.start()  # the thread opens the file and writes the header: no I/O here
        with self._lock:
            self._writer = self._last = w
        return self.status()

    def stop(self, t: float | None = None, sender: str = "") -> dict[str, Any]:
        """End the file being recorded (loop thread): no cycle after this one goes in; the
        stop itself is the file's last `/operator` message. `NotAvailable` when idle."""
        w = self._writer
        if w is None:
            raise NotAvailable("not recording")
        if t is not None:
            w.push_operator(
                {
                    "t": t,
                    "wall_time_ns": time.time_ns(),
                    "kind": "recording",
                    "sender": sender,
                    "args": {"action": "stop"},
                    "ok": True,
                    "result": {"file": w.name},
                    "error": None,
                }
            )
        with self._lock:
            self._writer = None
        w.stop()
        return self.status()

    def wait_finished(self, timeout: float = STOP_WAIT) -> bool:
        """After `stop`: wait (caller's thread) until the last file is finished."""
        w = self._last
        return True if w is None else w.join(timeout)

    def status(self) -> dict[str, Any]:
        """`{active, dir, file, duration, bytes, cycles, dropped, complete, error}`: the file
        being recorded, else the last one (file None before any)."""
        w = self._last
        base = {"active": self._writer is not None, "dir": str(self.directory)}
        if w is None:
            return {**base, "file": None, "duration": 0.0, "bytes": 0, "cycles": 0,
                    "dropped": 0, "complete": False, "error": None}  # fmt: skip
        s = w.status()
        s.pop("active", None)
        return {**base, **s}

    # -- files ------------------------------------------------------------------------------

    def _file_name(self) -> str:
        stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
        if stamp == self._last_stamp:
            self._seq += 1
            return f"jointguard-{stamp}-{self._seq + 1}.mcap"
        self._last_stamp, self._seq = stamp, 0
        return f"jointguard-{stamp}.mcap"

    def list(self) -> list[dict[str, Any]]:
        """The recordings in the directory, newest first: `name`, `size` (bytes),
        `duration` (s, None when unknown), `complete`, `active`."""
        try:
            files = [p for p in self.directory.iterdir() if _NAME.fullmatch(p.name)]
        except OSError:
            return []
        files = [p for p in files if p.is_file() and not p.is_symlink()]
        files.sort(key=_age_key, reverse=True)
        active = self._writer
        out = []
        for p in files[:MAX_LISTED]:
            if active is not None and active.name == p.name:
                out.append({"name": p.name, "size": active.bytes, "duration": active.duration,
                            "complete": False, "active": True})  # fmt: skip
                continue
            try:
                st = p.stat()
            except OSError:
                continue
            size = st.st_size
            cached = self._summaries.get(p.name)
            if cached is not None and cached[:2] == (st.st_mtime_ns, size):
                duration, complete = cached[2:]
            else:
                duration, complete = _summary(p)
                if len(self._summaries) > 4 * MAX_LISTED:
                    self._summaries.clear()
                self._summaries[p.name] = (st.st_mtime_ns, size, duration, complete)
            out.append({"name": p.name, "size": size, "duration": duration,
                        "complete": complete, "active": False})  # fmt: skip
        return out

    def path_of(self, name: str) -> Path:
        """The file of a listed recording; `InvalidInput` for a bad name, `LookupError`
        for one that is not there, `NotAvailable` for the one being recorded."""
        check_name(name)
        p = self.directory / name
        if not p.is_file() or p.is_symlink() or p.parent.resolve() != self.directory.resolve():
            raise LookupError(f"no recording named {name!r} in {self.directory}")
        w = self._writer
        if w is not None and w.name == name:  # still growing: a download would be torn
            raise NotAvailable(f"{name} is being recorded; stop the recording to download it")
        return p


def _summary(path: Path) -> tuple[float | None, bool]:
    """(duration s, complete) from the file's summary; an unfinished file has none. The
    duration is that of its control cycles (the `recording` metadata, as the replay and
    the writer count it), else of all its messages (files written before it existed)."""
    from mcap.reader import make_reader

    try:
        with path.open("rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                return None, False
            names = {i.name for i in summary.metadata_indexes}
            if S.METADATA_RECORDING in names:
                for md in reader.iter_metadata():
                    if md.name == S.METADATA_RECORDING:
                        span = int(md.metadata["last_cycle_ns"]) - int(
                            md.metadata["first_cycle_ns"]
                        )
                        return span / 1e9, True
    except Exception:  # cut, corrupt or not MCAP: it is listed, as incomplete
        return None, False
    st = summary.statistics
    if not st.message_count:
        return 0.0, True
    return (st.message_end_time - st.message_start_time) / 1e9, True


def describe_session(robot: str, joints: Any, source: Any, dt: float) -> SessionInfo:
    """The static `SessionInfo` of a session on `source`: the product version, and the
    robot model with its MJCF (the source's `model_xml`, or built again from the
    simulator's config) so that the file shows the robot with nothing else at hand."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("jointguard")
    except PackageNotFoundError:
        v = "0"
    xml = getattr(source, "model_xml", None)
    sim = getattr(source, "simulator", None)
    if xml is None and sim is not None and getattr(sim, "cfg", None) is not None:
        from sim.model import build_mjcf

        xml = build_mjcf(sim.cfg)
    return SessionInfo(
        robot=robot,
        joints=tuple(joints),
        settings={},
        version=v,
        control_dt=float(dt),
        source=str(getattr(source, "kind", "")),
        model=getattr(source, "model", None),
        model_xml=xml,
    )


_OURS = re.compile(r"jointguard-(\d{8}T\d{6}Z)(?:-(\d+))?\.mcap")


def _age_key(p: Path) -> tuple[str, int, str]:
    """Sorts our file names by their UTC stamp and sequence (`-2`, `-3`... in the same
    second come after the first); other names after all of ours, by name."""
    m = _OURS.fullmatch(p.name)
    if m is None:
        return ("", 0, p.name)
    return (m.group(1), int(m.group(2) or 1), p.name)
