"""`ReplaySource`: a `Recording` played back as the session's source, with transport controls.

It satisfies `app.sources.Source` structurally (`recordings` sits below `app`
and cannot import it): `joints` are `RecordedJoint`s and cycles `ReplayCycle`s,
which carry every field of `JointSpec` / `SourceCycle` plus what a replay adds.

Transport (play, pause, speed, step, seek, loop) is called on the loop thread
only (the session queues it as a "replay" command); `status()` may be read
from any thread. While paused, `next_cycle()` answers None with `ended` False,
and the loop waits for commands. `pace()` tells the loop the wall-clock time
until the next cycle: the recording's own stamp gap divided by the speed
(0 = as fast as possible).

Clocks: `ReplayCycle.t_recording` is the recording's time; `ReplayCycle.t` is
the session's, equal to it until a backward seek or a loop wraps, after which
an offset keeps session time increasing (events, holds and planned contact
stay consistent). After a seek or a wrap the cycle has `restart` set, and the
session restarts its detector, so results are those of a fresh detector from
that point: with the recorded settings the recorded flags come back exactly.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, get_args

import numpy as np

from detector import signal_settings
from detector.command import grace_cycles

from .recording import RecordedJoint, Recording

__all__ = [
    "MAX_SPEED",
    "MIN_SPEED",
    "TRANSPORT_ACTIONS",
    "ReplayCycle",
    "ReplaySource",
    "TransportAction",
    "check_speed",
    "comparable_from",
    "phase_row",
]

#: play, pause, step (one cycle, paused), seek (to `t`), set (only speed and/or loop).
TransportAction = Literal["play", "pause", "step", "seek", "set"]
TRANSPORT_ACTIONS: tuple[str, ...] = get_args(TransportAction)

MIN_SPEED = 0.25
#: Above this a finite speed is refused; `math.inf` ("max") runs cycles back to back.
MAX_SPEED = 1000.0


def check_speed(speed: float) -> float:
    """A valid replay speed (`math.inf` = as fast as possible), or ValueError naming it."""
    try:
        x = float(speed)
    except (TypeError, ValueError):
        raise ValueError(f"speed: must be a number or 'max', got {speed!r}") from None
    if math.isinf(x) and x > 0:
        return x
    if not (MIN_SPEED <= x <= MAX_SPEED):
        raise ValueError(f"speed: must be within {MIN_SPEED}..{MAX_SPEED:g} or 'max', got {x:g}")
    return x


@dataclass(frozen=True)
class ReplayCycle:
    """One replayed cycle: `(n,)` arrays in `ReplaySource.joints` order (rad, rad/s, N·m).

    `t` s of the session clock, `t_recording` s of the recording's; `index` the row in
    the recording; `recorded_collision` `(n,)` bool the recorded flags, or None;
    `restart`: the first cycle after a seek or a loop's wrap (the detector restarts)."""

    t: float
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    q_des: np.ndarray
    qpos: np.ndarray | None
    t_recording: float
    index: int
    recorded_collision: np.ndarray | None = None
    restart: bool = False
    # The momentum residual's terms (`app.sources.SourceCycle`): computed from the recorded
    # joints for a recording of the mounted simulated THORMANG3 (`ReplaySource.set_dynamics`);
    # any other replay has no dynamic model and the residual modes are refused on it.
    momentum: np.ndarray | None = None
    beta: np.ndarray | None = None
    #: The recorded detector settings coming into force at this cycle (the operator changed
    #: them while recording; after a seek or wrap: those in force at this row), or None.
    settings: Mapping[str, Any] | None = None


class ReplaySource:
    """Plays `recording` (once, or looping) at `speed` × real time; starts playing unless
    `playing=False` (then paused on the first cycle, which is delivered so the view shows
    it). `model` is the `mujoco.MjModel` to draw (None: no 3D view)."""

    kind = "replay"

    def __init__(
        self,
        recording: Recording,
        *,
        speed: float = 1.0,
        loop: bool = False,
        playing: bool = True,
        model: Any = None,
        links: Sequence[str] = (),
    ) -> None:
        if recording.n_cycles < 2:
            raise ValueError(f"{recording.path}: a replay needs >= 2 cycles")
        self.recording = rec = recording
        self._t = np.asarray(rec.t, dtype=float)
        self._q, self._qd, self._tau, self._q_des = (
            np.asarray(a, dtype=float) for a in (rec.q, rec.qd, rec.tau, rec.q_des)
        )
        self._flags = None if rec.flags is None else np.asarray(rec.flags, dtype=bool)
        self._model = model
        self._qpos, self._qpos_map = _qpos_source(rec, model)
        self._links = tuple(links) or tuple(dict.fromkeys(j.link for j in rec.joints if j.link))
        settings = dict(rec.settings)
        self._dt = float(settings.get("dt") or rec.dt)
        #: The recorded detector settings (without `dt`, which the session takes from `dt`):
        #: the session starts from them, so a replay reproduces the recorded flags.
        defaults = {k: v for k, v in settings.items() if k != "dt"}
        #: Whether the residual's model terms can be computed here (`set_dynamics`).
        self.has_dynamics = _mounted_thormang3(rec)
        if not self.has_dynamics:
            # No model for this robot (or no base state): the signal part of its settings.
            defaults = signal_settings(defaults)
        self.detector_defaults: Mapping[str, Any] = defaults
        self._terms: Any = None
        self.robot = rec.robot
        self._speed = check_speed(speed)
        self._loop = bool(loop)
        self._playing = bool(playing)
        self._k = 0  # row delivered next
        self._last: int | None = None  # row delivered last
        self._last_t = -math.inf  # session time of the last delivered cycle
        self._offset = 0.0
        self._steps = 0 if playing else 1  # cycles to deliver while paused (the first frame)
        self._restart = True
        self._ended = False
        ours = rec.robot == "THORMANG3"
        self._markers = tuple(m for h in rec.hits if (m := _marker(h, ours)) is not None)
        # The recorded hits by the time they became known (contact, or launch for a miss).
        known = sorted(
            ((float(t), dict(h)) for h in rec.hits if (t := _known_at(h)) is not None),
            key=lambda th: th[0],
        )
        self._hit_times = [t for t, _ in known]
        self._hit_dicts = tuple(h for _, h in known)
        self._known: tuple[dict[str, Any], ...] = ()
        # Per hit, the session-time offset of the pass that passed it last (None: not yet
        # passed), and how many the current pass has passed (`hits_known`).
        self._hit_offset: list[float | None] = [None] * len(known)
        self._passed = 0
        self._phase_row = phase_row(rec)
        self._change_rows, self._changes = _settings_changes(rec, self._t, self.detector_defaults)
        if not self.has_dynamics:
            self._changes = [signal_settings(c) for c in self._changes]
        self._from_start = True  # played on from row 0 with no seek since

    # -- Source ----------------------------------------------------------------------------------

    def set_dynamics(self, wanted: bool) -> None:
        """Compute (or stop computing) the momentum residual's terms from the recorded q, qd
        and q_des on the perturbed model of `sim.dynamics`, as the live monitor did: a
        replay with the recorded residual settings flags what was recorded. ValueError
        where `has_dynamics` is False. Loop thread only."""
        if not wanted:
            self._terms = None
            return
        if not self.has_dynamics:
            raise ValueError(
                "the residual modes need a dynamic model: this recording is not of the "
                "mounted simulated THORMANG3"
            )
        if self._terms is None:
            from sim.dynamics import DynamicsModel, MomentumTerms

            self._terms = MomentumTerms(DynamicsModel(mounted=True), self._dt)

    @property
    def joints(self) -> tuple[RecordedJoint, ...]:
        return self.recording.joints

    @property
    def links(self) -> tuple[str, ...]:
        return self._links

    @property
    def model(self) -> Any:
        return self._model

    @property
    def dt(self) -> float:
        return self._dt

    @property
    def ended(self) -> bool:
        """True once the end is reached without looping (paused is not ended)."""
        return self._ended

    def next_cycle(self) -> ReplayCycle | None:
        if not self._playing:
            if self._steps <= 0:
                return None
            self._steps -= 1
        k = self._k
        if k >= len(self._t):
            if not self._loop:
                self._ended, self._playing, self._steps = True, False, 0
                return None
            self._jump(0)
            k = 0
        self._k, self._last = k + 1, k
        t = float(self._t[k] + self._offset)
        self._last_t = t
        restart, self._restart = self._restart, False
        restart |= self._from_start and k == self._phase_row
        settings = None
        if self._changes:
            i = int(np.searchsorted(self._change_rows, k, side="right")) - 1
            if restart:  # a fresh detector: the settings the recording had at this row
                settings = self._changes[i] if i >= 0 else dict(self.detector_defaults)
            elif i >= 0 and self._change_rows[i] == k:
                settings = self._changes[i]
        momentum = beta = None
        if self._terms is not None:
            if restart:
                self._terms.reset()
            momentum, beta = self._terms.step(self._q[k], self._qd[k], q_des=self._q_des[k])
        return ReplayCycle(
            t=t,
            momentum=momentum,
            beta=beta,
            q=self._q[k],
            qd=self._qd[k],
            tau=self._tau[k],
            q_des=self._q_des[k],
            qpos=self._qpos_at(k),
            t_recording=float(self._t[k]),
            index=k,
            recorded_collision=None if self._flags is None else self._flags[k],
            restart=restart,
            settings=settings,
        )

    def pace(self) -> float:
        """Wall-clock s from the cycle just delivered to the next (0: back to back)."""
        if math.isinf(self._speed):
            return 0.0
        k = self._k
        gap = self._t[k] - self._t[k - 1] if 0 < k < len(self._t) else self._dt
        return float(gap) / self._speed

    def close(self) -> None:
        pass

    # -- transport (loop thread) -----------------------------------------------------------------

    def play(self) -> None:
        if self._ended or self._k >= len(self._t):  # at the end: from the start again
            self._jump(0)
        self._playing, self._steps, self._ended = True, 0, False

    def pause(self) -> None:
        self._playing, self._steps = False, 0

    def step(self, cycles: int = 1) -> None:
        """Pause, then deliver `cycles` more cycles (stops at the end unless looping)."""
        self._playing = False
        if self._k >= len(self._t) and not self._loop:
            return
        self._ended = False
        self._steps += int(cycles)

    def seek(self, t: float) -> None:
        """Continue from the first cycle at or after recording time `t` (s); the detector
        restarts. Paused, the cycle at `t` is delivered at once (the view shows it)."""
        t0, t1 = float(self._t[0]), float(self._t[-1])
        if not (isinstance(t, int | float) and math.isfinite(t)) or not t0 <= t <= t1:
            raise ValueError(f"t: must be within the recording, {t0:g}..{t1:g} s, got {t!r}")
        self._jump(int(np.searchsorted(self._t, t, side="left")))
        self._ended = False
        if not self._playing:
            self._steps = 1

    def set_speed(self, speed: float) -> None:
        self._speed = check_speed(speed)

    def set_loop(self, on: bool) -> None:
        self._loop = bool(on)

    def _jump(self, k: int) -> None:
        self._k = k
        self._from_start = k == 0
        self._restart = True
        # Session time keeps increasing: no offset unless the jump goes back in time.
        self._offset = max(0.0, self._last_t + self._dt - float(self._t[k]))
        # The new pass passes the hits from row k on anew; those before keep their pass.
        self._passed = bisect.bisect_left(self._hit_times, float(self._t[k]))

    # -- reads (any thread) ----------------------------------------------------------------------

    def transport(self) -> dict[str, Any]:
        """`playing`, `speed` (× real time, or "max") and `ended`: what paces the loop."""
        speed = "max" if math.isinf(self._speed) else self._speed
        return {"playing": self._playing, "speed": speed, "ended": self._ended}

    def hits_known(self, t: float) -> tuple[dict[str, Any], ...]:
        """The recording's hits (`GET /api/hits` objects) known at session time `t` s (the
        recording's time plus the current pass's offset: after a seek back the session's
        clock goes on): contact (or, for a miss, launch) at or before it, oldest first;
        what the live monitor knew then, so replayed events meet their hits. A hit the
        current pass has passed carries this pass's times (a seek back replays its
        detection: the new event must meet it); one passed only in an earlier pass, that
        pass's. Rebuilt only when the current pass passes one more."""
        n = bisect.bisect_right(self._hit_times, t - self._offset)
        if n > self._passed:
            for i in range(self._passed, n):
                self._hit_offset[i] = self._offset
            self._passed = n
            known = [
                _shifted(h, off)
                for h, off in zip(self._hit_dicts, self._hit_offset, strict=True)
                if off is not None
            ]
            known.sort(key=lambda h: _known_at(h) or 0.0)
            self._known = tuple(known)
        return self._known

    def status(self) -> dict[str, Any]:
        """The `GET /api/replay` object (times in s of the recording's clock). After a
        seek, the cycle it goes to (delivered at the loop's next cycle)."""
        last = self._last
        if self._restart and self._k < len(self._t):  # a jump not yet delivered
            last = self._k
        rec = self.recording
        return {
            "file": rec.path,
            "robot": rec.robot,
            "position": float(self._t[last if last is not None else 0]),
            "start": float(self._t[0]),
            "end": float(self._t[-1]),
            "duration": rec.duration,
            "cycle": -1 if last is None else int(last),
            "n_cycles": rec.n_cycles,
            "speed": "max" if math.isinf(self._speed) else self._speed,
            "playing": self._playing,
            "loop": self._loop,
            "ended": self._ended,
            "recorded_flags": self._flags is not None,
            "hits": list(self._markers),
            "notes": list(rec.notes),
            "complete": rec.complete,
        }

    def _qpos_at(self, k: int) -> np.ndarray | None:
        if self._qpos is not None:
            return self._qpos[k]
        if self._qpos_map is None:
            return None
        base, adr, cols = self._qpos_map
        out = base.copy()
        out[adr] = self._q[k, cols]
        return out


def _mounted_thormang3(rec: Recording) -> bool:
    """A recording of the mounted simulated THORMANG3: its joints, in their order."""
    from sim.robot import JOINTS

    same = [j.id for j in rec.joints] == [j.id for j in JOINTS]
    return same and bool(rec.metadata.get("sim", {}).get("mounted", True))


def _settings_changes(
    rec: Recording, t: np.ndarray, initial: Mapping[str, Any]
) -> tuple[np.ndarray, list[dict[str, Any]]]:
    """Rows at which the recording's detector settings changed (a successful `config`
    command of `/operator`, applied before the first cycle after its time) and the
    settings in force from each (the recorded keys, without `dt`)."""
    rows: list[int] = []
    changes: list[dict[str, Any]] = []
    for a in sorted(rec.operator, key=lambda a: a.get("t", 0.0)):
        result = a.get("result")
        if a.get("kind") != "config" or not a.get("ok", True) or not isinstance(result, dict):
            continue
        row = int(np.searchsorted(t, float(a["t"]), side="right"))
        new = {k: result[k] for k in initial if k in result}
        if row < len(t) and new:
            if rows and rows[-1] == row:
                changes[-1] = new
            else:
                rows.append(row)
                changes.append(new)
    return np.array(rows, dtype=int), changes


def phase_row(rec: Recording) -> int:
    """Row at which a second detector restart re-aligns block updates with the recorded
    detector's (it held `detector_samples_held` samples before the file's first cycle, so
    its blocks began on rows where that count plus the row is a multiple of the window);
    -1 when nothing needs aligning."""
    held = rec.metadata.get("detector_samples_held")
    window = rec.settings.get("window")
    if rec.settings.get("update", "block") != "block" or not isinstance(held, int) or not window:
        return -1
    row = (-held) % int(window)
    return row if row else -1


def comparable_from(rec: Recording, cfg: Any) -> int:
    """The first row from which a fresh detector of settings `cfg` (a `DetectorConfig`) can
    give the recorded flags: 0 for a file that starts with its session; for one started
    mid-session (the live detector was warm), once the fresh one is ready (on the recorded
    blocks: `phase_row`), once a commanded change before the file's start can no longer
    hold a grace (`grace` cycles and the 3 a change is judged from) and, with the
    residual's adaptive limit, once that limit has its `W + G` cycles of history (before,
    a fresh limit is the static one where the live one was already lowered)."""
    held = rec.metadata.get("detector_samples_held", 0)
    if not held:
        return 0
    row = phase_row(rec) if cfg.update == "block" else -1
    warm = max(cfg.window, grace_cycles(cfg) + 3)
    if cfg.uses_residual:
        warm = max(warm, cfg.adaptive_cycles + cfg.adaptive_guard_cycles)
    return min(rec.n_cycles, warm + max(row, 0))


_HIT_TIMES = ("t", "t_request", "t_launch", "t_contact", "t_end")


def _shifted(hit: dict[str, Any], offset: float) -> dict[str, Any]:
    """`hit` with its times moved by `offset` s (the pass's session-time offset)."""
    if offset == 0.0:
        return hit
    return {
        **hit,
        **{k: hit[k] + offset for k in _HIT_TIMES if isinstance(hit.get(k), int | float)},
    }


def _known_at(hit: Mapping[str, Any]) -> Any:
    t = hit.get("t_contact")
    return hit.get("t_launch") if t is None else t


def _marker(hit: Mapping[str, Any], simulated: bool) -> dict[str, Any] | None:
    """A hit on the timeline: at its first contact (or its launch, for a mallet that missed);
    `simulated`: our simulator's hit, whose preset its speed or impulse tells."""
    t = hit.get("t_contact")
    if t is None:
        t = hit.get("t_launch")
    if t is None:
        return None
    return {
        "hit_id": hit.get("hit_id"),
        "link": hit.get("link"),
        "t": float(t),
        "contact": hit.get("t_contact") is not None,
        "intensity": _intensity(hit) if simulated else hit.get("intensity"),
    }


def _intensity(hit: Mapping[str, Any]) -> str | None:
    from sim import intensity_of

    return intensity_of(hit)


def _qpos_source(
    rec: Recording, model: Any
) -> tuple[np.ndarray | None, tuple[np.ndarray, np.ndarray, np.ndarray] | None]:
    """The recorded `qpos` when it fits `model`, else a map that poses the model's joints of
    the same names from `q` (everything else at the model's `qpos0`), else nothing."""
    if model is None:
        return None, None
    if rec.qpos is not None and np.shape(rec.qpos)[1:] == (model.nq,):
        return np.asarray(rec.qpos, dtype=float), None
    import mujoco

    adr, cols = [], []
    for c, j in enumerate(rec.joints):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j.name)
        hinge = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        if jid >= 0 and int(model.jnt_type[jid]) in hinge:
            adr.append(int(model.jnt_qposadr[jid]))
            cols.append(c)
    if not adr:
        return None, None
    return None, (np.array(model.qpos0, dtype=float), np.array(adr), np.array(cols))
