"""The monitoring session: one loop thread at the control rate.

    Source → Detector.step → EventLog.update → Reaction → Sinks (latest slot, stream, ...)

Operator commands (hits, motions, targets, settings, planned contacts, stop
clear) are validated on the caller's thread, then enter ONE thread-safe queue
and are applied by the loop at the next cycle boundary; every command answers
through a future so callers see the result (a hit ID) or the error. The
session implements `web.protocol.MonitorBackend`.
"""

from __future__ import annotations

import logging
import os
import queue
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future
from typing import Any

import numpy as np

from app.cycle import Cycle
from app.errors import InvalidInput, LoopNotRunning, NotAvailable
from app.events import EventLog
from app.health import LoopHealth
from app.reaction import Reaction, chain_of
from app.settings import AppSettings
from app.sinks import Sink, StreamHub
from app.sources import Controls, SimSource, Source
from app.validate import check_config_changes, check_hit, check_planned, check_targets
from app.view import view_frame
from web.protocol import JointMeta, ViewFrame

__all__ = ["Session"]

log = logging.getLogger(__name__)

REPLY_TIMEOUT = 5.0  # s a caller waits for the loop to apply a command
_HIT_LIVE = 3.0  # s after launch during which a hit's ground truth is still changing
_HIT_ACTIVE = ("pending", "flying", "contact")  # sim.HitRecord.status of a hit in progress
_REFRESH_EVERY = 4  # cycles between snapshot refreshes while something is changing


class Session:
    """Source, detector, event tracker and reaction, run by one loop thread.

    Call `start()` to run the loop and `close()` to stop it. Everything public
    is thread-safe. Commands raise `InvalidInput` (a `ValueError` naming the
    field), `NotAvailable` (the source cannot do it) or `LoopNotRunning`.
    """

    def __init__(
        self,
        settings: AppSettings | None = None,
        source: Source | None = None,
        sinks: Sequence[Sink] = (),
    ) -> None:
        from detector import Detector, DetectorConfig

        self.settings = settings = settings or AppSettings()
        self._source = source or SimSource(seed=settings.seed, control_dt=settings.control_dt)
        self._controls = self._source if isinstance(self._source, Controls) else None
        self._specs = tuple(self._source.joints)
        self._joints = tuple(JointMeta(j.id, j.name, j.link, j.servo) for j in self._specs)
        self._links = tuple(self._source.links)
        ids = [j.id for j in self._specs]
        self._index_of_id = {j.id: i for i, j in enumerate(self._specs)}
        try:
            # A source may calibrate the paper's preset to its sensors; the settings win.
            base = dict(getattr(self._source, "detector_defaults", {}))
            cfg = DetectorConfig(dt=self._source.dt, **{**base, **dict(settings.detector)})
        except TypeError as e:
            raise ValueError(f"detector settings: {e}") from None
        self._cfg = cfg
        self._det = Detector(cfg, n_joints=len(ids), joint_ids=ids)
        self._events = EventLog(ids, settings.events, settings.match_window, self._source.dt)
        names = [j.name for j in self._specs]
        self._reaction = Reaction(names, settings.policy, settings.hold_time)
        self._planned_until = np.full(len(ids), -np.inf)

        self.stream = StreamHub(settings.stream_queue)
        self._sinks: list[Sink] = [self.stream, *sinks]
        self._commands: queue.SimpleQueue[tuple[Callable[[], Any], Future]] = queue.SimpleQueue()
        self.health_stats = LoopHealth(settings.health_window)
        self._latest: Cycle | None = None
        self._t = 0.0
        self._index = 0
        self._hits: tuple[dict[str, Any], ...] = ()
        self._hits_live_until = -np.inf
        self._config = self._config_dict()
        self._ended = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- lifecycle ---------------------------------------------------------------------------

    def start(self) -> Session:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="jointguard-loop", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        """Stop the loop, fail pending commands, close the sinks and the source."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self._fail_pending()
        for sink in self._sinks:
            try:
                sink.close()
            except Exception:
                log.exception("closing sink %r", sink)
        self._source.close()

    def __enter__(self) -> Session:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive() and not self._stop.is_set()

    # -- MonitorBackend: reads ---------------------------------------------------------------

    @property
    def joints(self) -> tuple[JointMeta, ...]:
        return self._joints

    @property
    def joint_specs(self) -> tuple[Any, ...]:
        """`JointSpec`s (with limits) in detector column order."""
        return self._specs

    @property
    def links(self) -> tuple[str, ...]:
        return self._links

    @property
    def model(self) -> Any:
        return self._source.model

    @property
    def source_kind(self) -> str:
        return self._source.kind

    @property
    def motions(self) -> tuple[str, ...]:
        return tuple(self._controls.motions) if self._controls else ()

    @property
    def t(self) -> float:
        """Session time of the newest cycle, s."""
        return self._t

    def latest_cycle(self) -> Cycle | None:
        return self._latest

    def latest(self) -> ViewFrame | None:
        c = self._latest
        if c is None:
            return None
        frame = c._cache.get("view")
        if frame is None:
            frame = c._cache["view"] = view_frame(
                c, self._events.snapshot, self._hits, self.health(), self._config
            )
        return frame

    def state(self) -> dict[str, Any] | None:
        """The `GET /api/state` object of the newest cycle, or None before the first."""
        c = self._latest
        return None if c is None else c.state()

    def health(self) -> dict[str, Any]:
        h = self.health_stats.snapshot()
        return {
            "status": "ok" if self.running else "stopped",
            "source": self._source.kind,
            "t": self._t,
            "fast": self.settings.fast,
            "control_dt": self._source.dt,
            "source_ended": self._ended,
            "policy": self._reaction.policy,
            "stop_latched": self._reaction.latched,
            "stream_clients": self.stream.n_clients,
            "stream_dropped": self.stream.dropped,
            **h,
        }

    def robot(self) -> dict[str, Any]:
        return {
            "name": "THORMANG3",
            "joints": [
                {
                    "id": j.id,
                    "name": j.name,
                    "servo": j.servo,
                    "link": j.link,
                    "chain": chain_of(j.name),
                    "limits": {"lower": j.lower, "upper": j.upper, "velocity": j.velocity},
                }
                for j in self._specs
            ],
            "links": list(self._links),
            "chains": {k: list(v) for k, v in self._reaction.chains.items()},
            "motions": list(self.motions),
        }

    def config(self) -> dict[str, Any]:
        return dict(self._config)

    def hits(self) -> list[dict[str, Any]]:
        return list(self._hits)

    def events(self, since: float | None = None) -> list[dict[str, Any]]:
        """Events open at or after `since` (s); all of them when None."""
        evs = self._events.snapshot
        if since is None:
            return list(evs)
        return [e for e in evs if e["t_end"] is None or max(e["t_end"], e["t_start"]) >= since]

    # -- MonitorBackend: commands ------------------------------------------------------------

    def hit(
        self,
        link: str,
        *,
        intensity: str | None = "medium",
        point: Sequence[float] | None = None,
        direction: Sequence[float] | None = None,
        speed: float | None = None,
        impulse: float | None = None,
        at: float | None = None,
        mode: str | None = None,
    ) -> int:
        return self.launch_hit(
            link,
            intensity=intensity,
            point=point,
            direction=direction,
            speed=speed,
            impulse=impulse,
            at=at,
            mode=mode,
        )["hit_id"]

    def launch_hit(self, link: str, **kwargs: Any) -> dict[str, Any]:
        """Launch the mallet; `{"hit_id", "t"}` (session time of the launch, s)."""
        controls = self._need_controls("hits")
        args = check_hit(
            self._links,
            link,
            kwargs.get("intensity"),
            kwargs.get("speed"),
            kwargs.get("impulse"),
            kwargs.get("point"),
            kwargs.get("direction"),
            kwargs.get("at"),
            kwargs.get("mode"),
            self._t,
        )

        def apply() -> dict[str, Any]:
            hit_id = controls.hit(**args)
            self._hits = tuple(controls.hit_records())
            self._hits_live_until = max(self._hits_live_until, (args["at"] or self._t) + _HIT_LIVE)
            return {"hit_id": hit_id, "t": args["at"] if args["at"] is not None else self._t}

        return self._call(apply)

    def set_config(self, changes: Mapping[str, Any]) -> dict[str, Any]:
        check_config_changes(self._cfg, changes)  # refuse bad input before queueing

        def apply() -> dict[str, Any]:
            cfg, reaction = check_config_changes(self._cfg, changes)
            if cfg is not self._cfg:
                self._det.reconfigure(cfg)
                self._cfg = cfg
            if "policy" in reaction:
                self._reaction.set_policy(reaction["policy"])
            if "hold_time" in reaction:
                self._reaction.hold_time = reaction["hold_time"]
            self._config = self._config_dict()
            return dict(self._config)

        return self._call(apply)

    def set_motion(self, name: str) -> None:
        controls = self._need_controls("motions")
        if name not in controls.motions:
            raise InvalidInput("name", f"unknown motion {name!r}; known: {', '.join(self.motions)}")
        self._call(lambda: controls.set_motion(name))

    def set_targets(self, targets: Mapping[str, float]) -> None:
        controls = self._need_controls("teleoperation")
        checked = check_targets(self._specs, targets)
        self._call(lambda: controls.set_targets(checked))

    def declare_planned(self, joint_ids: Sequence[int], duration: float) -> dict[str, Any]:
        ids = check_planned(self._specs, joint_ids, duration)

        def apply() -> dict[str, Any]:
            t0, t1 = self._t, self._t + float(duration)
            self._events.declare_planned(ids, t0, t1)
            cols = [self._index_of_id[i] for i in ids]
            self._planned_until[cols] = np.maximum(self._planned_until[cols], t1)
            return {"joints": ids, "t_start": t0, "t_end": t1}

        return self._call(apply)

    def clear_stop(self) -> dict[str, Any]:
        def apply() -> dict[str, Any]:
            was = self._reaction.latched
            self._reaction.clear_stop()
            return {"cleared": was, "t": self._t}

        return self._call(apply)

    # -- internals ---------------------------------------------------------------------------

    def _need_controls(self, what: str) -> Controls:
        if self._controls is None:
            raise NotAvailable(
                f"{what} need the simulated robot; this session's source is {self._source.kind!r}"
            )
        return self._controls

    def _config_dict(self) -> dict[str, Any]:
        d = self._cfg.to_dict()
        d["policy"] = self._reaction.policy
        d["hold_time"] = self._reaction.hold_time
        return d

    def _call(self, fn: Callable[[], Any]) -> Any:
        """Run `fn` on the loop thread at the next cycle boundary and return its result."""
        if not self.running:
            raise LoopNotRunning("the session loop is not running")
        fut: Future = Future()
        self._commands.put((fn, fut))
        try:
            return fut.result(timeout=REPLY_TIMEOUT)
        except TimeoutError:
            fut.cancel()
            raise LoopNotRunning(
                f"the session loop did not apply the command within {REPLY_TIMEOUT} s"
            ) from None

    def _apply_commands(self) -> None:
        while True:
            try:
                fn, fut = self._commands.get_nowait()
            except queue.Empty:
                return
            if not fut.set_running_or_notify_cancel():
                continue
            try:
                fut.set_result(fn())
            except Exception as e:  # the error goes back to the caller; the loop carries on
                fut.set_exception(e)

    def _fail_pending(self) -> None:
        while True:
            try:
                _, fut = self._commands.get_nowait()
            except queue.Empty:
                return
            if fut.set_running_or_notify_cancel():
                fut.set_exception(LoopNotRunning("the session loop stopped"))

    def _run(self) -> None:
        dt = self._source.dt
        fast = self.settings.fast
        if not fast:
            _raise_priority()
        deadline = time.monotonic()
        while not self._stop.is_set():
            start = time.monotonic()
            try:
                self._apply_commands()
                ran = self._cycle()
            except Exception as e:
                # A failing cycle is reported in health and the loop carries on.
                self.health_stats.error(f"{type(e).__name__}: {e}")
                if self.health_stats.errors <= 5 or self.health_stats.errors % 1000 == 0:
                    log.exception("cycle %d failed", self._index)
                ran = True
            if not ran:  # the source has ended: wait for commands or close()
                self._stop.wait(dt)
                continue
            end = time.monotonic()
            overrun = False
            if fast:
                time.sleep(0)  # offer the GIL to the API threads
            else:
                deadline += dt
                delay = deadline - end
                if delay > 0:
                    time.sleep(delay)
                else:
                    overrun = True
                    if delay < -dt:  # more than a cycle late: re-anchor instead of bursting
                        deadline = end
            self.health_stats.record(start, end - start, overrun)
        self._fail_pending()

    def _cycle(self) -> bool:
        """One control cycle; False when the source has ended."""
        s = self._source.next_cycle()
        if s is None:
            self._ended = True
            return False
        out = self._det.step(s.q, s.qd, s.tau, s.q_des)
        t = s.t
        planned = t <= self._planned_until
        changed = self._events.update(t, out.collision, out.conditions)
        change = self._reaction.update(t, out.collision & ~planned)
        if self._controls is not None and (change.hold or change.resume):
            if change.resume:
                self._controls.resume(change.resume)
            if change.hold:
                self._controls.hold(change.hold)
        k = self._index
        refresh_hits = t <= self._hits_live_until and k % _REFRESH_EVERY == 0
        if refresh_hits and self._controls is not None:
            self._hits = hits = tuple(self._controls.hit_records())
            if any(h.get("status") in _HIT_ACTIVE for h in hits):
                self._hits_live_until = max(self._hits_live_until, t + _HIT_LIVE)
        if changed or refresh_hits or (self._events.any_open and k % _REFRESH_EVERY == 0):
            self._events.refresh(t, self._hits)
        cycle = Cycle(
            index=k,
            t=t,
            sample=s,
            out=out,
            planned=planned,
            held=self._reaction.held,
            stop_latched=self._reaction.latched,
            policy=self._reaction.policy,
            source=self._source.kind,
            joints=self._specs,
            wall_time=time.time(),
        )
        self._t = t
        self._index = k + 1
        self._latest = cycle
        for sink in self._sinks:
            try:
                sink.on_cycle(cycle)
            except Exception:
                log.exception("sink %r failed", sink)
        return True


def _raise_priority() -> None:
    """Give the real-time loop thread a better nice value than the process's other
    threads and than browsers on the same machine, where the OS allows it (root or
    CAP_SYS_NICE); otherwise it runs as it is. Not in --fast mode, which never sleeps."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), -10)
    except (OSError, AttributeError):
        pass
