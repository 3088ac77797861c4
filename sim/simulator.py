"""Simulator: the humanoid, its servos and sensors, motions, hits and reaction hooks.

One :meth:`Simulator.step` is one control cycle (``cfg.control_dt``): the desired positions
for the cycle are computed and held while the physics runs ``cfg.substeps`` steps, then the
servos are read. Every per-joint array is (29,) in :data:`sim.robot.JOINTS` order (ascending
THORMANG3 ID 1..29). Not thread-safe: call it from one thread (the session loop).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import mujoco
import numpy as np

from . import motions as _motions
from . import robot
from .config import SimConfig
from .hitspec import DEFAULT_INTENSITY, HitMode, HitSpec, Intensity
from .mallet import HitForceHook, HitManager, HitRecord
from .model import build_model
from .obstacles import ObstaclePose, ObstacleSpec
from .obstacles_pool import ObstaclePool
from .obstacles_retract import PathHistory
from .sensors import SensorModel

JointRef = str | int
#: Control cycles of motion goals computed at once (0.256 s).
GOAL_BLOCK = 32
_NO_GOALS = np.empty((0, len(robot.JOINTS)))


@dataclass(frozen=True)
class Sample:
    """One control cycle's readings. ``t``: session time (s) at the end of the cycle;
    ``q`` rad, ``qd`` rad/s, ``tau`` N·m as the servos report them; ``q_des`` rad, the desired
    positions held during the cycle. Each (29,) float64 in ``Simulator.joints`` order."""

    t: float
    cycle: int
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    q_des: np.ndarray


def _new_sample(
    t: float, cycle: int, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, q_des: np.ndarray
) -> Sample:
    """`Sample(t, cycle, q, qd, tau, q_des)` at half the cost: a frozen dataclass's
    `__init__` sets each field through `object.__setattr__`; the fields go straight into
    the instance dict here (the same object: equal, frozen, same repr)."""
    smp = object.__new__(Sample)
    smp.__dict__.update(t=t, cycle=cycle, q=q, qd=qd, tau=tau, q_des=q_des)
    return smp


class Simulator:
    """The simulated THORMANG3-class humanoid. See docs/sim.md."""

    def __init__(self, cfg: SimConfig | None = None) -> None:
        self.cfg = cfg = cfg or SimConfig()
        self.model: mujoco.MjModel = build_model(cfg)
        self.data: mujoco.MjData = mujoco.MjData(self.model)
        self.joints: tuple[robot.JointInfo, ...] = robot.JOINTS
        m = self.model
        jids = [m.joint(j.name).id for j in self.joints]
        self._qadr = np.array([m.jnt_qposadr[i] for i in jids])
        self._dadr = np.array([m.jnt_dofadr[i] for i in jids])
        self._act = np.array([m.actuator(j.name).id for j in self.joints])
        self._kp = np.array([j.servo_class.kp for j in self.joints])
        self._kv = np.array([j.servo_class.kv for j in self.joints])
        self._robot_bodies = np.array([m.body(name).id for name in robot.LINKS])
        self.rng = np.random.default_rng(cfg.seed)
        self._sensors = SensorModel(cfg, self.rng)
        self.data.qpos[self._qadr] = _motions.DEFAULT
        self.data.ctrl[self._act] = _motions.DEFAULT
        mujoco.mj_forward(m, self.data)
        self._smoother = _motions.Smoother(_motions.DEFAULT, cfg.control_dt)
        # MjData's arrays are fixed views of its buffers: fetched once, not every cycle.
        self._qpos, self._qvel = self.data.qpos, self.data.qvel
        self._ctrl, self._force = self.data.ctrl, self.data.actuator_force
        # The joints' actuators are a contiguous block (built in JOINTS order): writing a
        # view of it is a plain copy, not a fancy-indexed one, each cycle.
        a0, n = int(self._act[0]), len(self._act)
        self._ctrl_j: np.ndarray | None = None
        if np.array_equal(self._act, np.arange(a0, a0 + n)):
            self._ctrl_j = self._ctrl[a0 : a0 + n]
        self._idx = np.stack([self._qadr, self._dadr, self._act]).astype(np.int64)
        self._hits = HitManager(m, self.data, cfg)
        self._obstacles = ObstaclePool(m, self.data, cfg.control_dt)
        self._path = PathHistory(len(self.joints), cfg.control_dt)  # for `retract`
        # Ground truth of self-contact at every physics step (`watch_self_contact`).
        self._link_body = np.zeros(m.nbody, dtype=bool)
        self._link_body[[m.body(name).id for name in robot.LINKS]] = True
        self._watch_self = False
        self._touched = False
        self._cycle = 0
        self._motion = "idle"
        self._motion_t0 = 0.0
        self._targets = _motions.DEFAULT.copy()
        self._held = np.zeros(len(self.joints), dtype=bool)
        self._any_held = False
        self._hold_q = np.zeros(len(self.joints))
        self._gain = np.ones(len(self.joints))
        self._last: Sample | None = None
        self._goals, self._goals_c0 = _NO_GOALS, 0  # motion goals of cycles c0.. (`step`)
        self.set_motion(cfg.motion)

    # ------------------------------------------------------------------ clock
    @property
    def t(self) -> float:
        """Session time (s): cycles run times ``control_dt``, to the ns (a product of
        floats reads 14.136000000000001 after 1767 cycles)."""
        return _ns(self._cycle * self.cfg.control_dt)

    @property
    def cycle(self) -> int:
        return self._cycle

    @property
    def last(self) -> Sample | None:
        """The latest sample (None before the first step)."""
        return self._last

    # ------------------------------------------------------------------ stepping
    def step(self) -> Sample:
        """Advance one control cycle and return what the servos report."""
        cfg, m, d = self.cfg, self.model, self.data
        t0 = self.t
        if self._hits.pending:
            self._hits.start_cycle(t0)
        if self._motion == "teleop":
            goal = self._targets  # read, never kept: the smoother copies what it keeps
        else:
            k = self._cycle - self._goals_c0
            if k >= len(self._goals):
                self._fill_goals()
                k = 0
            goal = self._goals[k]
        q_des = self._smoother.update(goal)
        if self._any_held:
            if self._path.active:
                self._path.advance(self._hold_q)
            q_des[self._held] = self._hold_q[self._held]
            self._smoother.v[self._held] = 0.0
        self._path.record(q_des)
        if self._ctrl_j is not None:
            np.copyto(self._ctrl_j, q_des)
        else:
            self._ctrl[self._act] = q_des
        obstacles = self._obstacles.active
        if obstacles:
            self._obstacles.start_cycle(t0)
        watch, self._touched = self._watch_self, False
        if self._hits.active or obstacles or watch:
            hits = self._hits.active
            for k in range(cfg.substeps):
                if hits:
                    self._hits.before_step()
                mujoco.mj_step(m, d)
                if hits:
                    self._hits.after_step(_ns(t0 + k * cfg.timestep))
                if obstacles:
                    self._obstacles.after_step(_ns(t0 + k * cfg.timestep))
                if watch and d.ncon and not self._touched:
                    pairs = m.geom_bodyid[d.contact.geom[: d.ncon]]
                    self._touched = bool(self._link_body[pairs].all(axis=1).any())
            if obstacles:
                self._obstacles.end_cycle()
        else:
            mujoco.mj_step(m, d, cfg.substeps)
        self._cycle += 1
        q, qd, tau = self._sensors.read_state(self._qpos, self._qvel, self._force, self._idx)
        self._last = smp = _new_sample(self.t, self._cycle, q, qd, tau, q_des.copy())
        return smp

    def _fill_goals(self) -> None:
        """The running motion's goals for the next `GOAL_BLOCK` cycles, at once: a motion is
        a pure function of time, and one vectorised call costs what one cycle's did (the
        same bits as `_goal` row by row: elementwise arithmetic)."""
        c0 = self._cycle
        ts = np.arange(c0, c0 + GOAL_BLOCK, dtype=float) * self.cfg.control_dt
        self._goals = _motions.MOTION_FUNCS[self._motion].block(ts - self._motion_t0)
        self._goals_c0 = c0

    def run(self, duration: float) -> list[Sample]:
        """Step for ``duration`` s; the samples of every cycle."""
        return [self.step() for _ in range(round(duration / self.cfg.control_dt))]

    def true_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noise-free (q rad, qd rad/s, actuator torque N·m), (29,) each, now."""
        d = self.data
        return (
            d.qpos[self._qadr].copy(),
            d.qvel[self._dadr].copy(),
            d.actuator_force[self._act].copy(),
        )

    # ------------------------------------------------------------------ motions
    @property
    def motions(self) -> tuple[str, ...]:
        """Names accepted by :meth:`set_motion`."""
        return tuple(_motions.MOTION_FUNCS)

    @property
    def motion(self) -> str:
        """The running motion, or ``"teleop"`` after :meth:`set_targets`."""
        return self._motion

    def set_motion(self, name: str) -> None:
        """Run motion ``name`` from now; the desired positions blend into it smoothly."""
        if name not in _motions.MOTION_FUNCS:
            raise ValueError(f"unknown motion {name!r}; motions: {', '.join(self.motions)}")
        self._motion, self._motion_t0 = name, self.t
        self._goals, self._goals_c0 = _NO_GOALS, self._cycle
        self._smoother.reset_goal_velocity()

    def set_targets(self, targets: dict[str, float]) -> None:
        """Teleoperation: move the named joints to ``targets`` (name or ID -> rad), reached
        smoothly within velocity limits; other joints keep their current goal."""
        if not isinstance(targets, dict) or not targets:
            raise ValueError("targets must be a non-empty {joint name: rad} mapping")
        goal = self._goal(self.t)
        for key, value in targets.items():
            j = robot.joint_by_id(key) if isinstance(key, int) else robot.joint_by_name(key)
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise ValueError(f"target for {j.name} must be a finite number, got {value!r}")
            if not (j.lower <= value <= j.upper):
                raise ValueError(
                    f"target {value} rad for {j.name} is outside its limits [{j.lower}, {j.upper}]"
                )
            goal[robot.JOINT_IDS.index(j.id)] = value
        self._targets = goal
        self._motion = "teleop"
        self._smoother.reset_goal_velocity()

    def _goal(self, t: float) -> np.ndarray:
        if self._motion == "teleop":
            return self._targets.copy()
        return _motions.MOTION_FUNCS[self._motion](t - self._motion_t0)

    # ------------------------------------------------------------------ reaction hooks
    def hold(self, names: Iterable[JointRef] | JointRef) -> None:
        """Hold the given joints (names or IDs) where they are commanded now: the
        manoeuvre stops (the paper's Execution layer). Commanding the measured
        position instead would step every joint by its gravity sag, which the
        detector then sees as a new collision."""
        idx = robot.index_of(names)
        current = self._last.q_des if self._last is not None else self.true_state()[0]
        self._hold_q[idx] = current[idx]
        self._held[idx] = True
        self._any_held = bool(self._held.any())
        self._obstacles.note_hold(self._held, self.t)

    def retract(self, names: Iterable[JointRef] | JointRef) -> None:
        """Hold the given joints and back them off along the path they were commanded along
        (the last `sim.obstacles_retract.RETRACT_TIME` s, backwards, one cycle per cycle),
        then keep them there: a clamped link leaves the way it came."""
        self.hold(names)
        self._path.start(robot.index_of(names))

    def lower_gains(self, names: Iterable[JointRef] | JointRef, factor: float) -> None:
        """Scale the servo gains (kp, kv) of the given joints by ``factor`` in (0, 1]."""
        if not (isinstance(factor, int | float) and 0 < factor <= 1):
            raise ValueError(f"factor must be in (0, 1], got {factor!r}")
        idx = robot.index_of(names)
        self._gain[idx] = factor
        self._apply_gains()

    def resume(self, names: Iterable[JointRef] | JointRef | None = None) -> None:
        """Release holds and restore gains of the given joints (all when None); they blend
        back into the running motion."""
        idx = list(range(len(self.joints))) if names is None else robot.index_of(names)
        self._held[idx] = False
        self._any_held = bool(self._held.any())
        self._path.stop(idx)
        self._obstacles.note_hold(self._held, self.t)
        self._gain[idx] = 1.0
        self._apply_gains()

    @property
    def held(self) -> tuple[str, ...]:
        return tuple(j.name for j, h in zip(self.joints, self._held) if h)

    @property
    def gain_factors(self) -> np.ndarray:
        """(29,) current gain scale per joint."""
        return self._gain.copy()

    def _apply_gains(self) -> None:
        m = self.model
        kp, kv = self._kp * self._gain, self._kv * self._gain
        m.actuator_gainprm[self._act, 0] = kp
        m.actuator_biasprm[self._act, 1] = -kp
        m.actuator_biasprm[self._act, 2] = -kv

    # ------------------------------------------------------------------ hits
    def hit(
        self,
        link: str,
        intensity: Intensity | None = DEFAULT_INTENSITY,
        speed: float | None = None,
        impulse: float | None = None,
        point=None,
        direction=None,
        mode: HitMode = "mallet",
        at: float | None = None,
        duration: float | None = None,
    ) -> int:
        """Queue a virtual hit on ``link`` (a CSV link name); returns its ``hit_id``.

        ``intensity`` light/medium/hard, or an explicit ``speed`` (m/s, mallet) or
        ``impulse`` (N·s: the pulse's impulse, or the mallet's momentum). ``point`` (3,) and
        ``direction`` (3,) in the world frame (m); by default a point on the link's outer
        surface and a direction into it. ``mode``: ``"mallet"`` (physical head) or
        ``"pulse"`` (half-sine force of ``duration`` s). ``at``: session time to launch
        (default now; earlier times mean now); launches happen at cycle boundaries.
        ValueError names any bad argument.
        """
        rec = self._hits.plan(
            link,
            self.t,
            intensity=intensity,
            speed=speed,
            impulse=impulse,
            point=point,
            direction=direction,
            mode=mode,
            at=at,
            duration=duration,
        )
        return rec.hit_id

    def launch(self, spec: HitSpec) -> int:
        """Queue the hit `spec` (see `Simulator.hit`); returns its ``hit_id``."""
        return self.hit(**spec.sim_kwargs())

    def watch_hit_forces(self, hook: HitForceHook | None) -> None:
        """Call ``hook(record, t0, forces)`` after every physics step in which a hit acts
        (a mallet's contacts, a pulse's force; `HitForce`, world frame), while the step's
        kinematics are in ``data`` (for ``mj_jac``); None stops it. Ground truth for
        benchmarks: a hook slows contact steps down."""
        self._hits.force_hook = hook

    @property
    def pending_hits(self) -> int:
        """Hits waiting for their launch time or a free mallet."""
        return len(self._hits.pending)

    @property
    def hits(self) -> list[HitRecord]:
        """Ground truth of every hit so far, oldest first (records update while in flight)."""
        return list(self._hits.records)

    @property
    def active_mallets(self) -> tuple[str, ...]:
        """Body names of the mallet heads out of their parking spot now (draw these)."""
        names = self._hits.mallet_names
        return tuple(n for n, busy in zip(names, self._hits.mallet_busy) if busy)

    @property
    def hit_active(self) -> bool:
        """True while a mallet is out or a pulse is being applied."""
        return self._hits.active or bool(self._hits.pending)

    # ------------------------------------------------------------------ obstacles
    def add_obstacle(self, spec: ObstacleSpec) -> int:
        """Put an obstacle into the scene now; its id. `ObstacleCapacityError` (a
        ValueError) when all `sim.obstacles.MAX_OBSTACLES` slots are in use,
        `ObstacleOverlapError` (too) when it would be inside a link (nothing is placed)."""
        return self._obstacles.add(spec, self.t)

    def move_obstacle(self, obstacle_id: int, pose: ObstaclePose) -> None:
        """Re-pose an obstacle (world frame); KeyError naming the id if there is none,
        `ObstacleOverlapError` when the pose is inside a link (it stays where it was)."""
        self._obstacles.move(obstacle_id, pose)

    def remove_obstacle(self, obstacle_id: int) -> None:
        """Take an obstacle out of the scene; KeyError naming the id if there is none."""
        self._obstacles.remove(obstacle_id)

    @property
    def obstacles(self) -> list[dict]:
        """The obstacles in the scene (JSON-able dicts, pose now), oldest first."""
        return self._obstacles.state()

    @property
    def obstacles_active(self) -> bool:
        """An obstacle is in the scene or a contact with one is still open."""
        return self._obstacles.active

    @property
    def obstacle_contacts(self) -> list:
        """Ground truth of every robot-obstacle contact (`sim.contacts.ContactRecord`),
        oldest first; open ones update while they last."""
        return list(self._obstacles.records)

    # ------------------------------------------------------------------ inspection
    def contacts(self) -> list[tuple[str, str]]:
        """Body-name pairs in contact now (robot, floor "world", mallets)."""
        d, m = self.data, self.model
        out = []
        for g1, g2 in d.contact.geom[: d.ncon]:
            b1, b2 = m.geom_bodyid[g1], m.geom_bodyid[g2]
            out.append(
                (
                    mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b1),
                    mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b2),
                )
            )
        return out

    def watch_self_contact(self, on: bool = True) -> None:
        """Check for self-contact after every physics step of each cycle (not only at the
        cycle's end, where a touch of a few ms between two samples is missed); read it
        from `self_contact_in_cycle`. Ground truth for benchmarks: it costs the one-call
        physics step of a plain cycle."""
        self._watch_self = bool(on)

    @property
    def self_contact_in_cycle(self) -> bool:
        """Whether two robot links touched at any physics step of the last cycle (needs
        `watch_self_contact`; False otherwise)."""
        return self._touched

    def self_contacts(self) -> list[tuple[str, str]]:
        """Pairs of robot links touching each other now (should be empty in any motion)."""
        links = set(robot.LINKS)
        return [(a, b) for a, b in self.contacts() if a in links and b in links]

    def joint_index(self, key: JointRef) -> int:
        """Position of a joint (name or ID) in the per-joint arrays."""
        return robot.index_of(key)[0]


def _ns(t: float) -> float:
    """`t` (s) rounded to the ns: the times every record of the simulator carries."""
    return round(t, 9)
