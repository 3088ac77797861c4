"""`RecordingWriter`: one MCAP file written from its own thread.

The control loop only calls `push(cycle)` / `push_operator(action)`: a length
check and a `deque.append` of a reference, never a serialisation or a disk
write. The writer thread drains the queue, encodes (CDR with numpy, protobuf,
JSON) and writes; when the queue is full (`WriterConfig.queue_cycles`, the disk
is too slow) a cycle is dropped and counted instead of the loop waiting.
Chunks are flushed about every `flush_interval` s, so a killed process loses at
most about that much (read the cut file with `read_recording`, or mend it with
`recordings.recover`).

A cycle is duck-typed (see `CycleLike`): `app.cycle.Cycle` is one.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from . import schemas as S
from .encoder import McapEncoder, call_quietly
from .errors import RecordingError
from .info import CycleLike, SessionInfo, WriterConfig, session_metadata

__all__ = ["CycleLike", "RecordingWriter", "SessionInfo", "WriterConfig", "session_metadata"]

log = logging.getLogger(__name__)


_GONE = "the file was deleted while being recorded: what was written is lost"


class RecordingWriter:
    """Writes one recording to `output` (a path, or a binary file object for tests).

    `events` and `hits` (optional callables returning the session's `GET /api/events`
    and `GET /api/hits` lists) are polled from the writer thread; an object is written
    when it first appears and again whenever it changes.
    """

    def __init__(
        self,
        output: str | Path | IO[bytes],
        info: SessionInfo,
        cfg: WriterConfig | None = None,
        events: Callable[[], Sequence[Mapping[str, Any]]] | None = None,
        hits: Callable[[], Sequence[Mapping[str, Any]]] | None = None,
        contacts: Callable[[], Sequence[Mapping[str, Any]]] | None = None,
    ) -> None:
        self.cfg = cfg = cfg or WriterConfig()
        self.info = info
        self.path = None if hasattr(output, "write") else Path(output)
        self.name = self.path.name if self.path is not None else "<stream>"
        self._output = output
        self._events_fn, self._hits_fn = events, hits
        self._contacts_fn = contacts  # robot-obstacle contacts: the /contacts topic
        # Contacts finished before this file began are not written (as events and hits).
        self._known_contacts = {
            c["contact_id"]: c for c in call_quietly(contacts) if c.get("status") == "done"
        }
        # What the session knew before this file began (taken now, at the start's cycle):
        # finished objects of before are not written; later ones and changes are.
        self._before = (list(call_quietly(events)), list(call_quietly(hits)))
        self._cycles: deque[Any] = deque()
        self._actions: deque[Any] = deque()
        self._accepting = True
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.dropped = 0  # cycles refused because the queue was full (loop thread only)
        self.dropped_actions = 0
        self.cycles = 0  # cycles written
        self.bytes = 0  # bytes in the file at the last flush
        self.t_first: float | None = None
        self.t_last: float | None = None
        self.error: str | None = None
        self.cpu_time = 0.0  # s of CPU the writer thread has used (updated at each flush)
        self.complete = False  # finished with a summary and index
        self._file: IO[bytes] | None = None
        self.start_wall_ns = time.time_ns()
        self._done = threading.Event()

    # -- loop thread ------------------------------------------------------------------------

    def push(self, cycle: CycleLike) -> bool:
        """Queue a cycle (a reference). False, and counted in `dropped`, when it is full."""
        if not self._accepting:
            return False
        if len(self._cycles) >= self.cfg.queue_cycles:
            self.dropped += 1
            return False
        self._cycles.append(cycle)
        return True

    def push_operator(self, action: Any) -> bool:
        """Queue an operator action (anything with `.to_dict()` and `.t`, or a dict with "t")."""
        if not self._accepting:
            return False
        if len(self._actions) >= self.cfg.queue_actions:
            self.dropped_actions += 1
            return False
        self._actions.append(action)
        return True

    # -- lifecycle --------------------------------------------------------------------------

    def start(self) -> RecordingWriter:
        if self._thread is None:
            self._thread = threading.Thread(
                target=self._run, name=f"jointguard-recorder:{self.name}", daemon=True
            )
            self._thread.start()
        return self

    def stop(self) -> None:
        """Refuse new data, write what is queued, finish the file (returns at once)."""
        self._accepting = False
        self._stop.set()

    def join(self, timeout: float | None = None) -> bool:
        """Wait for the file to be finished; True when it is."""
        return self._done.wait(timeout)

    def close(self, timeout: float | None = 30.0) -> None:
        self.stop()
        if self._thread is not None:
            self._thread.join(timeout)

    @property
    def active(self) -> bool:
        return not self._done.is_set()

    @property
    def duration(self) -> float:
        """s of session time from the first to the last cycle written."""
        if self.t_first is None or self.t_last is None:
            return 0.0
        return round(self.t_last - self.t_first, 9)  # ns: no 0.015999999999998238 s

    def status(self) -> dict[str, Any]:
        """`{file, active, duration (s), bytes, cycles, dropped, complete, error}` (JSON-safe)."""
        return {
            "file": self.name,
            "active": self.active,
            "duration": self.duration,
            "bytes": self.bytes,
            "cycles": self.cycles,
            "dropped": self.dropped + self.dropped_actions,
            "queued": len(self._cycles),
            "complete": self.complete,
            "error": self.error,
        }

    # -- writer thread ----------------------------------------------------------------------

    def _run(self) -> None:
        f = None
        try:
            f = self._file = self._open()
            self._session = McapEncoder(f, self.info, self.cfg, self.start_wall_ns)
            self._loop(self._session)
            self._session.finish()
            self.cpu_time = time.thread_time()
            if self._unlinked():  # written to the end, into a file no one can open
                self.error = _GONE
            else:
                self.complete = True
        except Exception as e:
            self.error = f"{type(e).__name__}: {e}"
            log.exception("recording %s failed", self.name)
        finally:
            self._accepting = False
            self._cycles.clear()
            if f is not None:
                try:
                    self.bytes = f.tell()
                except (OSError, ValueError):
                    pass
                if self.path is not None:
                    try:
                        f.close()
                    except OSError:
                        log.exception("closing %s", self.name)
            self._done.set()

    def _unlinked(self) -> bool:
        """The file being written was deleted (or its directory was)."""
        f = self._file
        if self.path is None or f is None:
            return False
        try:
            return os.fstat(f.fileno()).st_nlink == 0
        except (OSError, ValueError, AttributeError):  # not a real file (tests' stand-ins)
            return False

    def _open(self) -> IO[bytes]:
        if self.path is None:
            return self._output  # type: ignore[return-value]
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            return open(self.path, "xb")
        except OSError as e:
            raise RecordingError(self.path, f"cannot create the recording: {e}") from None

    def _loop(self, fs: McapEncoder) -> None:
        cfg = self.cfg
        last_flush = last_poll = time.monotonic()
        self._known_events, self._known_hits = fs.baseline(*self._before)
        while True:
            stopping = self._stop.is_set()
            busy = False
            while self._actions:
                fs.write_action(self._actions.popleft())
                busy = True
            n = len(self._cycles)
            for _ in range(n):
                c = self._cycles.popleft()
                fs.write_cycle(c)
                if self.t_first is None:
                    self.t_first = float(c.t)
                self.t_last = float(c.t)
                self.cycles += 1
                busy = True
                if self._actions:  # keep actions near the cycle they happened at
                    break
            now = time.monotonic()
            if stopping or now - last_poll >= cfg.poll_interval:
                last_poll = now
                fs.write_changes(S.TOPIC_EVENTS, self._events_fn, self._known_events, "event_id")
                fs.write_changes(S.TOPIC_HITS, self._hits_fn, self._known_hits, "hit_id")
                if self._contacts_fn is not None:
                    fs.write_changes(
                        S.TOPIC_CONTACTS, self._contacts_fn, self._known_contacts, "contact_id"
                    )
            if now - last_flush >= cfg.flush_interval:
                last_flush = now
                fs.flush()
                self.bytes = fs.tell()
                self.cpu_time = time.thread_time()
                if self.error is None and self._unlinked():
                    self.error = _GONE
            if stopping and not self._cycles and not self._actions:
                return
            if not busy:
                self._stop.wait(0.01)
