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
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.commands import CommandKind, OperatorAction, Sender
from app.cycle import Cycle
from app.errors import Busy, InvalidInput, LoopNotRunning, NotAvailable, StopLatched
from app.events import EventLog
from app.health import GcPauses, LoopHealth
from app.limits import RateLimit
from app.obstacles import ObstacleBook, ObstacleNotFound
from app.reaction import Reaction, chain_of
from app.recorder import DEFAULT_RECORD_DIR, Recorder, describe_session
from app.replay import replay_command, replay_source
from app.settings import POLICIES, AppSettings
from app.sinks import Sink, StreamHub
from app.sources import Controls, SimSource, Source
from app.validate import (
    HIT_FIELDS,
    PRESETS,
    check_config_changes,
    check_hit,
    check_planned,
    check_targets,
    field_of,
    hit_spec,
)
from app.view import view_frame
from sim import HitCapacityError, HitSpec
from sim.obstacles import MAX_OBSTACLES, ObstaclePose, ObstacleSpec
from sim.obstacles_overlap import ObstacleOverlapError
from web.colors import Attention
from web.protocol import ACTING_CLIENT, JointMeta, ViewFrame

__all__ = ["Session"]

log = logging.getLogger(__name__)

REPLY_TIMEOUT = 5.0  # s a caller waits for the loop to apply a command
COMMAND_QUEUE = 64  # commands waiting for the loop at most (then `Busy`, HTTP 429)
COMMANDS_PER_CYCLE = 8  # commands the loop applies in one cycle at most
HIT_RATE = 20.0  # hits per second (sustained) a session accepts, all clients together
HIT_BURST = 20  # hits accepted at once before the rate applies
OPERATOR_LOG = 256  # operator actions kept in memory
_HIT_LIVE = 3.0  # s after launch during which a hit's ground truth is still changing
_HIT_ACTIVE = ("pending", "flying", "contact")  # sim.HitRecord.status of a hit in progress
_REFRESH_EVERY = 4  # cycles between snapshot refreshes while something is changing


@dataclass(frozen=True)
class _Command:
    kind: CommandKind
    args: Mapping[str, Any]
    sender: Sender
    fn: Callable[[], Any]
    future: Future


def _who(sender: Sender) -> Sender:
    """`view:CLIENT` for an action of the 3D view's client CLIENT (`ACTING_CLIENT`)."""
    client = ACTING_CLIENT.get()
    return f"view:{client}" if sender == "view" and client is not None else sender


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
        self._presets = {
            "paper": DetectorConfig(dt=self._source.dt),
            "default": DetectorConfig(dt=self._source.dt, **base),
            "startup": cfg,
        }
        self._det = Detector(cfg, n_joints=len(ids), joint_ids=ids)
        self._attention = Attention(len(ids), self._source.dt)
        self._check_dynamics(cfg)
        self._sync_dynamics()
        self._events = EventLog(ids, settings.events, settings.match_window, self._source.dt)
        names = [j.name for j in self._specs]
        self._reaction = Reaction(names, settings.policy, settings.hold_time)
        self._planned_until = np.full(len(ids), -np.inf)
        self._reaction_status = self._reaction.status()  # replaced, never mutated

        self.stream = StreamHub(settings.stream_queue, settings.stream_clients, dt=self._source.dt)
        self.recorder = Recorder(
            settings.record_dir or DEFAULT_RECORD_DIR,
            lambda: describe_session(
                self.robot()["name"], self._specs, self._source, self._source.dt
            ),
            self.config,
            self.events,
            self.hits,
            # Read at the start's cycle boundary: lets a replay re-align the block updates.
            state=lambda: {"detector_samples_held": self._det.samples_held},
            contacts=self.contacts,
        )
        self._sinks: list[Sink] = [self.stream, self.recorder, *sinks]
        self._commands: queue.Queue[_Command] = queue.Queue(maxsize=COMMAND_QUEUE)
        self._operator_log: deque[OperatorAction] = deque(maxlen=OPERATOR_LOG)
        self._hit_rate = RateLimit(HIT_RATE, HIT_BURST)
        self.health_stats = LoopHealth(settings.health_window)
        self.gc_pauses = GcPauses()
        self._latest: Cycle | None = None
        self._t = 0.0
        self._index = 0
        self._hits: tuple[dict[str, Any], ...] = ()
        self._hits_live_until = -np.inf
        self._replay_hits: tuple[dict[str, Any], ...] = ()  # a replay's, as last known
        self._obstacle_book = ObstacleBook(self._source.dt, settings.match_window)
        self._obstacles_live_until = -np.inf
        self._config = self._config_dict()
        self._operator_config = False  # the operator changed detector settings (replay)
        self._ended = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- lifecycle ---------------------------------------------------------------------------

    def start(self) -> Session:
        if self._thread is None:
            self.gc_pauses.install()
            self._thread = threading.Thread(target=self._run, name="jointguard-loop", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        """Stop the loop, fail pending commands, close the sinks and the source."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self.gc_pauses.uninstall()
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
    def policies(self) -> tuple[str, ...]:
        """The reaction policies `set_config({"policy": ...})` accepts."""
        return POLICIES

    @property
    def presets(self) -> tuple[str, ...]:
        """The detector presets `set_config({"preset": ...})` starts from."""
        return PRESETS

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
                c,
                self._events.snapshot,
                self._hits,
                self.health(),
                self._config,
                self._reaction_status,
                self._obstacle_book.obstacles,
                self._obstacle_book.contacts,
                motion=getattr(self._source, "motion", None),
            )
        return frame

    def state(self) -> dict[str, Any] | None:
        """The `GET /api/state` object of the newest cycle, or None before the first."""
        c = self._latest
        return None if c is None else c.state()

    def health(self) -> dict[str, Any]:
        h = self.health_stats.snapshot()
        transport = getattr(self._source, "transport", None)  # a replay's
        return {
            "status": "ok" if self.running else "stopped",
            "source": self._source.kind,
            "t": self._t,
            "fast": self.settings.fast,
            "control_dt": self._source.dt,
            "source_ended": self._ended,
            "policy": self._reaction.policy,
            "stop_latched": self._reaction.latched,
            "reaction": self._reaction_status,
            "stream_clients": self.stream.n_clients,
            "stream_dropped": self.stream.dropped,
            "recording": self.recorder.status(),
            "gc": self.gc_pauses.snapshot(),
            **h,
            # A replay's loop runs at its speed, or not at all while paused (the view's rate
            # badge says so rather than "far behind").
            **({"replay": transport()} if transport is not None else {}),
        }

    def robot(self) -> dict[str, Any]:
        return {
            "name": getattr(self._source, "robot", "THORMANG3"),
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

    def obstacles(self) -> list[dict[str, Any]]:
        """The obstacles in the scene (`GET /api/obstacles`), pose now, oldest first."""
        return list(self._obstacle_book.obstacles)

    def contacts(self) -> list[dict[str, Any]]:
        """Ground truth of every robot-obstacle contact (`GET /api/contacts`), oldest first."""
        return list(self._obstacle_book.contacts)

    def events(self, since: float | None = None) -> list[dict[str, Any]]:
        """Events open at or after `since` (s); all of them when None."""
        evs = self._events.snapshot
        if since is None:
            return list(evs)
        return [e for e in evs if e["t_end"] is None or max(e["t_end"], e["t_start"]) >= since]

    # -- MonitorBackend: commands ------------------------------------------------------------
    # Each command is validated on the caller's thread (bad input never reaches the loop),
    # then applied by the loop through `_call`. `sender` says who sent it, for the
    # operator log ("api:HOST:PORT", "view:CLIENT", "cli", ...).

    def hit(
        self,
        link: str,
        *,
        intensity: str | None = None,
        point: Sequence[float] | None = None,
        direction: Sequence[float] | None = None,
        speed: float | None = None,
        impulse: float | None = None,
        at: float | None = None,
        mode: str | None = None,
        sender: Sender = "view",
    ) -> int:
        spec = hit_spec(
            link,
            intensity=intensity,
            point=point,
            direction=direction,
            speed=speed,
            impulse=impulse,
            at=at,
            mode=mode,
        )
        return self.launch_hit(spec, sender=sender)["hit_id"]

    def launch_hit(self, spec: HitSpec, *, sender: Sender = "api") -> dict[str, Any]:
        """Launch the mallet; `{"hit_id", "t"}` (session time of the launch, s)."""
        controls = self._need_controls("hits")
        check_hit(spec, self._links, self._t)
        if not self._hit_rate.take():
            raise Busy(f"hits: at most {self._hit_rate.describe()}; try again shortly")

        def apply() -> dict[str, Any]:
            try:
                hit_id = controls.launch(spec)
            except HitCapacityError as e:
                raise Busy(f"hits: {e}") from None
            except ValueError as e:  # what only the simulator can judge (a point, a link)
                raise InvalidInput(field_of(str(e), HIT_FIELDS, "link"), str(e)) from None
            self._hits = tuple(controls.hit_records())
            t0 = spec.at if spec.at is not None else self._t
            self._hits_live_until = max(self._hits_live_until, t0 + _HIT_LIVE)
            return {"hit_id": hit_id, "t": t0}

        return self._call("hit", spec.to_dict(), apply, sender)

    # -- obstacles (issue 13; app/obstacles.py, sim/obstacles.py) ------------------------------

    def add_obstacle(self, spec: ObstacleSpec, *, sender: Sender = "api") -> dict[str, Any]:
        """Put an obstacle into the scene; its `GET /api/obstacles` object. `NotAvailable`
        (409) when all `MAX_OBSTACLES` slots are in use or the source is not the simulator."""
        controls = self._need_obstacles()
        if not isinstance(spec, ObstacleSpec):
            raise InvalidInput("obstacle", "must be a sim.obstacles.ObstacleSpec")
        if len(self._obstacle_book.obstacles) >= MAX_OBSTACLES:
            raise NotAvailable(f"obstacles: all {MAX_OBSTACLES} are placed; remove one first")

        def apply() -> dict[str, Any]:
            try:
                oid = controls.add_obstacle(spec)
            except ObstacleOverlapError as e:  # inside a link, as the robot stands now
                raise InvalidInput("position", str(e)) from None
            except ValueError as e:  # the pool is full (it filled while this was queued)
                raise NotAvailable(str(e)) from None
            return self._obstacle_applied(oid)

        return self._call("obstacle", {"action": "add", **spec.to_dict()}, apply, sender)

    def move_obstacle(
        self, obstacle_id: int, pose: ObstaclePose, *, sender: Sender = "api"
    ) -> dict[str, Any]:
        """Re-pose an obstacle (world frame); its object. `ObstacleNotFound` for a bad id."""
        controls = self._need_obstacles()
        oid = self._obstacle_id(obstacle_id)
        if not isinstance(pose, ObstaclePose):
            raise InvalidInput("position", "must be a sim.obstacles.ObstaclePose")

        def apply() -> dict[str, Any]:
            try:
                controls.move_obstacle(oid, pose)
            except KeyError as e:
                raise ObstacleNotFound("id", str(e.args[0])) from None
            except ObstacleOverlapError as e:  # it stays where it was
                raise InvalidInput("position", str(e)) from None
            return self._obstacle_applied(oid)

        args = {"action": "move", "id": oid, **pose.to_dict()}
        return self._call("obstacle", args, apply, sender)

    def remove_obstacle(self, obstacle_id: int, *, sender: Sender = "api") -> dict[str, Any]:
        """Take an obstacle out of the scene: `{"id", "removed": True}`."""
        controls = self._need_obstacles()
        oid = self._obstacle_id(obstacle_id)

        def apply() -> dict[str, Any]:
            try:
                controls.remove_obstacle(oid)
            except KeyError as e:
                raise ObstacleNotFound("id", str(e.args[0])) from None
            self._obstacle_applied(None)
            return {"id": oid, "removed": True}

        return self._call("obstacle", {"action": "remove", "id": oid}, apply, sender)

    def _need_obstacles(self) -> Any:
        controls = self._need_controls("obstacles")
        if not hasattr(controls, "add_obstacle"):
            raise NotAvailable(f"obstacles need the simulator; the source is {self._source.kind!r}")
        return controls

    def _obstacle_id(self, obstacle_id: Any) -> int:
        if isinstance(obstacle_id, bool) or not isinstance(obstacle_id, int):
            raise InvalidInput("id", f"must be an obstacle id (int), got {obstacle_id!r:.40}")
        if not any(o["id"] == obstacle_id for o in self._obstacle_book.obstacles):
            known = ", ".join(str(o["id"]) for o in self._obstacle_book.obstacles) or "none"
            raise ObstacleNotFound("id", f"no obstacle {obstacle_id}; obstacles: {known}")
        return obstacle_id

    def _obstacle_applied(self, oid: int | None) -> dict[str, Any]:
        """Loop thread, after a change: fresh snapshots; obstacle `oid`'s object."""
        self._refresh_obstacles(self._t)
        self._obstacles_live_until = np.inf
        return next((o for o in self._obstacle_book.obstacles if o["id"] == oid), {})

    def _refresh_obstacles(self, t: float) -> bool:
        """Loop thread: new obstacle/contact snapshots; True when the contacts changed."""
        c: Any = self._controls
        if c is None or not hasattr(c, "contact_records"):
            return False
        return self._obstacle_book.refresh(
            c.obstacle_state(), c.contact_records(), self._events.snapshot, t
        )

    def set_config(self, changes: Mapping[str, Any], *, sender: Sender = "view") -> dict[str, Any]:
        """Apply a partial settings change (detector and reaction) as one validated whole."""
        self._check_dynamics(
            check_config_changes(self._cfg, self._config, changes, self._presets)[0]
        )

        def apply() -> dict[str, Any]:
            # Validated again against the settings in force when it is applied: another
            # change may have landed in between.
            cfg, reaction = check_config_changes(self._cfg, self._config, changes, self._presets)
            if cfg != self._cfg:
                self._check_dynamics(cfg)
                self._det.reconfigure(cfg)
                self._cfg = cfg
                self._sync_dynamics()
                self._operator_config = True  # a replay stops following its recording's
            if "policy" in reaction:
                self._reaction.set_policy(reaction["policy"])
            if "hold_time" in reaction:
                self._reaction.hold_time = reaction["hold_time"]
            self._config = self._config_dict()
            return dict(self._config)

        return self._call("config", dict(changes), apply, sender)

    def set_motion(self, name: str, *, sender: Sender = "view") -> None:
        controls = self._need_controls("motions")
        if not isinstance(name, str) or name not in controls.motions:
            raise InvalidInput(
                "name", f"unknown motion {name!r:.60}; known: {', '.join(self.motions)}"
            )

        def apply() -> None:
            self._refuse_while_stopped(f"motion {name!r}")  # latched while it was queued?
            controls.set_motion(name)

        self._refuse_while_stopped(f"motion {name!r}")
        self._call("motion", {"name": name}, apply, sender)

    def set_targets(self, targets: Mapping[str, float], *, sender: Sender = "view") -> None:
        controls = self._need_controls("teleoperation")
        checked = check_targets(self._specs, targets)

        def apply() -> None:
            self._refuse_while_stopped("joint targets")
            controls.set_targets(checked)

        self._refuse_while_stopped("joint targets")
        self._call("targets", {"targets": checked}, apply, sender)

    def declare_planned(
        self, joint_ids: Sequence[int], duration: float, *, sender: Sender = "view"
    ) -> dict[str, Any]:
        ids = check_planned(self._specs, joint_ids, duration)

        def apply() -> dict[str, Any]:
            t0, t1 = self._t, self._t + float(duration)
            self._events.declare_planned(ids, t0, t1)
            cols = [self._index_of_id[i] for i in ids]
            self._planned_until[cols] = np.maximum(self._planned_until[cols], t1)
            return {"joints": ids, "t_start": t0, "t_end": t1}

        return self._call("planned", {"joints": ids, "duration": float(duration)}, apply, sender)

    def clear_stop(self, *, sender: Sender = "view") -> dict[str, Any]:
        """Unlatch a protective stop. The robot keeps the pose it held: that pose becomes
        its goal (teleoperation targets), so nothing moves until an operator starts a
        motion or sets targets; the old motion never resumes by itself."""

        def apply() -> dict[str, Any]:
            was = self._reaction.latched
            if was and self._controls is not None and self._latest is not None:
                q = self._latest.sample.q_des
                pose = {
                    j.name: float(np.clip(q[i], j.lower, j.upper))
                    for i, j in enumerate(self._specs)
                }
                try:
                    self._controls.set_targets(pose)
                except ValueError:  # never keep a stop latched over it; say so in the log
                    log.exception("stop clear: could not make the held pose the goal")
            self._reaction.clear_stop(self._t)
            self._reaction_status = self._reaction.status()
            return {"cleared": was, "t": self._t}

        return self._call("stop_clear", {}, apply, sender)

    # -- recording (app/recorder.py): start/stop are "recording" commands of the loop -------

    def recording_status(self) -> dict[str, Any]:
        return self.recorder.status()

    def start_recording(self, *, sender: Sender = "view") -> dict[str, Any]:
        """Begin a new MCAP file at the next cycle; its status. `NotAvailable` if recording."""
        self.recorder.prepare()
        return self._call("recording", {"action": "start"}, self.recorder.start, sender)

    def stop_recording(self, *, sender: Sender = "view") -> dict[str, Any]:
        """End the file after this cycle and wait until it is finished; its status."""
        sender = _who(sender)  # the file's last /operator message names it too
        self._call(
            "recording", {"action": "stop"}, lambda: self.recorder.stop(self._t, sender), sender
        )
        self.recorder.wait_finished()
        return self.recorder.status()

    def recordings(self) -> list[dict[str, Any]]:
        """The recordings in the recording directory (`GET /api/recordings`), newest first."""
        return self.recorder.list()

    def operator_log(self) -> list[dict[str, Any]]:
        """The most recent operator actions (`/operator` messages), oldest first."""
        return [a.to_dict() for a in tuple(self._operator_log)]

    # -- replay transport (app/replay.py) ----------------------------------------------------

    def replay_status(self) -> dict[str, Any]:
        """The `GET /api/replay` object; `NotAvailable` when the source is not a replay."""
        return replay_source(self._source).status()

    def replay_control(
        self,
        action: str,
        *,
        t: float | None = None,
        speed: float | str | None = None,
        loop: bool | None = None,
        sender: Sender = "view",
    ) -> dict[str, Any]:
        """Play, pause, step, seek (`t`, s of the recording), set `speed`/`loop`; answers
        the transport state once applied (a step's cycle runs right after)."""
        args, transport = replay_command(self._source, action, t=t, speed=speed, loop=loop)

        source = replay_source(self._source)

        def apply() -> dict[str, Any]:
            transport()
            self._ended = source.ended
            return source.status()

        return self._call("replay", args, apply, sender)

    # -- internals ---------------------------------------------------------------------------

    def _refuse_while_stopped(self, what: str) -> None:
        cause = self._reaction.stop_cause
        if self._reaction.latched:
            why = (
                ""
                if cause is None
                else (
                    f" at t = {cause.t:.2f} s by {', '.join(cause.joints) or 'an unplanned flag'}"
                )
            )
            raise StopLatched(
                f"{what} refused: a protective stop is latched{why}; "
                "clear it first ('Clear protective stop' in the 3D view, or POST /api/stop/clear)"
            )

    def _check_dynamics(self, cfg: Any) -> None:
        """A residual mode needs a source with a dynamic model (`set_dynamics`)."""
        able = getattr(self._source, "has_dynamics", hasattr(self._source, "set_dynamics"))
        if cfg.uses_residual and not able:
            raise InvalidInput(
                "mode",
                f"mode {cfg.mode!r} needs the momentum residual, which this session's "
                f"source ({self._source.kind!r}) cannot compute",
            )

    def _sync_dynamics(self) -> None:
        """Ask the source for the residual's terms exactly when the detector uses them."""
        set_dynamics = getattr(self._source, "set_dynamics", None)
        if set_dynamics is not None:
            set_dynamics(self._cfg.uses_residual)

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

    def _call(
        self, kind: CommandKind, args: Mapping[str, Any], fn: Callable[[], Any], sender: Sender
    ) -> Any:
        """Run `fn` on the loop thread at a cycle boundary and return its result.

        The queue is bounded (`Busy` when full) and the loop applies at most
        `COMMANDS_PER_CYCLE` a cycle, so no burst of requests can stretch a cycle.
        """
        if not self.running:
            raise LoopNotRunning("the session loop is not running")
        sender = _who(sender)
        fut: Future = Future()
        try:
            self._commands.put_nowait(_Command(kind, args, sender, fn, fut))
        except queue.Full:
            raise Busy(
                f"{COMMAND_QUEUE} commands are already waiting for the control loop; "
                "try again shortly"
            ) from None
        try:
            return fut.result(timeout=REPLY_TIMEOUT)
        except TimeoutError:
            fut.cancel()
            raise LoopNotRunning(
                f"the session loop did not apply the command within {REPLY_TIMEOUT} s"
            ) from None

    def _apply_commands(self) -> None:
        for _ in range(COMMANDS_PER_CYCLE):
            try:
                cmd = self._commands.get_nowait()
            except queue.Empty:
                return
            if not cmd.future.set_running_or_notify_cancel():
                continue
            result: Any = None
            error: str | None = None
            try:
                result = cmd.fn()
                cmd.future.set_result(result)
            except Exception as e:  # the error goes back to the caller; the loop carries on
                error = str(e)
                cmd.future.set_exception(e)
            self._announce(OperatorAction(self._t, cmd.kind, cmd.sender, cmd.args, result, error))

    def _announce(self, action: OperatorAction) -> None:
        """Hand an applied command to the operator log and to every sink that records it."""
        self._operator_log.append(action)
        for sink in self._sinks:
            on_operator = getattr(sink, "on_operator", None)
            if on_operator is not None:
                try:
                    on_operator(action)
                except Exception:
                    log.exception("sink %r failed on an operator action", sink)

    def _fail_pending(self) -> None:
        while True:
            try:
                cmd = self._commands.get_nowait()
            except queue.Empty:
                return
            if cmd.future.set_running_or_notify_cancel():
                cmd.future.set_exception(LoopNotRunning("the session loop stopped"))

    def _run(self) -> None:
        dt = self._source.dt
        pace = getattr(self._source, "pace", None)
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
            if not ran:  # the source has ended or is paused: wait for commands or close()
                self._stop.wait(dt)
                deadline = time.monotonic()  # a resumed replay starts a fresh schedule
                continue
            end = time.monotonic()
            overrun = False
            # A replay paces itself (its speed, its stamps); every other source runs at dt.
            period = dt if pace is None else pace()
            if fast or period <= 0:
                time.sleep(0)  # offer the GIL to the API threads
            else:
                deadline += period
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
            self._ended = getattr(self._source, "ended", True)  # a paused replay has not
            return False
        if getattr(s, "restart", False):  # a replay's seek or wrap: a fresh detector from here
            self._det.reset()
            self._attention.reset()
            if self._reaction.chains_held:
                self._reaction.release_holds()  # holds of another pass (a latched stop stays)
                self._reaction_status = self._reaction.status()
        recorded = getattr(s, "settings", None)  # a replay: settings its recording changed to
        if recorded is not None and not self._operator_config:
            cfg = self._cfg.replace(**recorded)
            if cfg != self._cfg:
                self._det.reconfigure(cfg)
                self._cfg = cfg
                self._config = self._config_dict()
        out = self._det.step(s.q, s.qd, s.tau, s.q_des, momentum=s.momentum, beta=s.beta)
        t = s.t
        planned = t <= self._planned_until
        changed = self._events.update(t, out)
        change = self._reaction.update(t, out.collision & ~planned)
        st, r = self._reaction_status, self._reaction
        if change.hold or change.resume or st["latched"] != r.latched or st["policy"] != r.policy:
            self._reaction_status = r.status()  # what holds and why, for other threads
        if self._controls is not None and (change.hold or change.resume):
            if change.resume:
                self._controls.resume(change.resume)
            if change.hold:
                retract = getattr(self._controls, "retract", None)
                if self._reaction.policy == "retract" and retract is not None:
                    retract(change.hold)
                else:
                    self._controls.hold(change.hold)
        k = self._index
        refresh_hits = t <= self._hits_live_until and k % _REFRESH_EVERY == 0
        known = getattr(self._source, "hits_known", None)
        if known is not None:  # a replay: the recorded hits, as they became known
            hits = known(t)
            if hits is not self._replay_hits:  # a new tuple: one more known, or re-passed
                self._replay_hits = self._hits = hits
                refresh_hits = True
        if refresh_hits and self._controls is not None:
            self._hits = hits = tuple(self._controls.hit_records())
            if any(h.get("status") in _HIT_ACTIVE for h in hits):
                self._hits_live_until = max(self._hits_live_until, t + _HIT_LIVE)
        contacts_changed = False
        if t <= self._obstacles_live_until and k % _REFRESH_EVERY == 0:
            contacts_changed = self._refresh_obstacles(t)
            if not getattr(self._controls, "obstacles_active", False):
                # Nothing in the scene, nothing touching: one last look after the matching
                # window (a late flag still finds its contact), then no more refreshes.
                self._obstacles_live_until = min(
                    self._obstacles_live_until, t + self.settings.match_window + 0.5
                )
        if (
            changed
            or refresh_hits
            or contacts_changed
            or (self._events.any_open and k % _REFRESH_EVERY == 0)
            or t >= self._events.outcome_due
        ):
            self._events.refresh(t, self._hits)
            self._hits = self._events.outcomes(t, self._hits)
            if self._obstacle_book.contacts:
                if changed:  # an event that just opened may be a contact's flag
                    self._refresh_obstacles(t)
                self._events.snapshot = self._obstacle_book.annotate_events(self._events.snapshot)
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
            contacts=self._obstacle_book.recent(t) if self._obstacle_book.contacts else (),
            attention=self._attention.update(out.conditions),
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
    """Put the real-time loop thread ahead of the process's other threads and of browsers
    on the same machine, where the OS allows it (root or CAP_SYS_NICE); otherwise it runs
    as it is. Not in --fast mode, which never sleeps. The thread asks for SCHED_FIFO
    (priority 10; the kernel's RT throttling still leaves other tasks 5 % of each second),
    falling back to nice −10: with a nice value alone, a browser rendering the 3D view in
    software on the same two cores pushed the 125 Hz loop to 121-122 Hz and a compute p99
    of 6 ms (154-173 overruns a minute); SCHED_FIFO held 124.1-124.6 Hz, p99 1.8-2.2 ms
    (55-84), one-minute runs of `python -m bench.monitor --browsers 1 --ws 0`."""
    tid = threading.get_native_id()
    try:
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(10))
        return
    except (OSError, AttributeError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, tid, -10)
    except (OSError, AttributeError):
        pass
