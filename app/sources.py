"""Where the session loop gets its joint signals: the `Source` protocol and the simulator source.

A replay source (recordings issue) and a live robot implement the same
protocol; the loop never needs to know which one it has. Sources that can be
acted on (hits, teleoperation, reaction hooks) also implement `Controls`.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from sim import HitSpec

__all__ = ["Controls", "JointSpec", "SimSource", "Source", "SourceCycle", "SourceKind"]

SourceKind = Literal["sim", "replay", "robot"]


@dataclass(frozen=True)
class JointSpec:
    """One monitored joint, in detector column order. Limits in rad, velocity limit in rad/s."""

    id: int
    name: str
    link: str
    servo: str
    lower: float
    upper: float
    velocity: float


@dataclass(frozen=True)
class SourceCycle:
    """One control cycle's signals: `(n,)` arrays in `Source.joints` order (rad, rad/s, N·m).

    `qpos` is the MuJoCo generalised position `(model.nq,)` for drawing, or None
    when the source has no model state. `momentum` (N·m·s) and `beta` (N·m), `(n,)`: the
    terms of the momentum residual from the source's dynamic model (`sim.dynamics`), or
    None when the detector does not ask for them (`wants_dynamics`) or the source has none.
    """

    t: float
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    q_des: np.ndarray
    qpos: np.ndarray | None = None
    momentum: np.ndarray | None = None
    beta: np.ndarray | None = None


class Source(Protocol):
    """A stream of control cycles. `next_cycle()` is only ever called from the loop thread."""

    @property
    def kind(self) -> SourceKind: ...

    @property
    def joints(self) -> Sequence[JointSpec]: ...

    @property
    def links(self) -> Sequence[str]:
        """Names of the robot's links (MuJoCo bodies), for hits and the view."""

    @property
    def model(self) -> Any:
        """The `mujoco.MjModel` the view draws, or None."""

    @property
    def dt(self) -> float:
        """The control cycle, s."""

    def next_cycle(self) -> SourceCycle | None:
        """The next cycle, or None when the source has ended (end of a recording)."""

    def close(self) -> None: ...


@runtime_checkable
class Controls(Protocol):
    """What an actuated source (the simulator, later a robot) lets the session do.

    Called from the loop thread only. Errors are `ValueError` naming the problem.
    """

    @property
    def motions(self) -> Sequence[str]: ...

    def launch(self, spec: HitSpec) -> int:
        """Queue a virtual hit; its `hit_id`. `sim.HitCapacityError` when too many wait."""

    def hit_records(self) -> list[dict[str, Any]]:
        """Ground truth of every hit so far (`GET /api/hits` objects)."""

    def set_motion(self, name: str) -> None: ...

    def set_targets(self, targets: Mapping[str, float]) -> None: ...

    def hold(self, names: Sequence[str]) -> None: ...

    def resume(self, names: Sequence[str]) -> None: ...


class SimSource:
    """The MuJoCo humanoid of `sim/` as a `Source` with `Controls`."""

    kind: SourceKind = "sim"

    def __init__(self, seed: int = 0, control_dt: float = 0.008, **sim_options: Any) -> None:
        from sim import SimConfig, Simulator

        fields = {f.name for f in dataclasses.fields(SimConfig)}
        options: dict[str, Any] = {"seed": seed, **sim_options}
        for name in ("control_dt", "dt"):
            if name in fields:
                options.setdefault(name, control_dt)
                break
        self._sim = Simulator(SimConfig(**options))
        self._joints = tuple(
            JointSpec(
                id=int(j.id),
                name=str(j.name),
                link=str(j.link),
                servo=str(j.servo),
                lower=float(j.lower),
                upper=float(j.upper),
                velocity=float(j.velocity),
            )
            for j in self._sim.joints
        )
        links = getattr(getattr(sys.modules.get("sim"), "robot", None), "LINKS", None)
        self._links = tuple(links) if links else _robot_links(self._sim.model, self._joints)
        self._dt = float(options.get("control_dt", options.get("dt", control_dt)))
        self._finished: dict[int, dict[str, Any]] = {}
        from sim.robot import detector_calibration

        #: Detector settings under the operator's: the preset calibrated to these sensors.
        self.detector_defaults: Mapping[str, Any] = detector_calibration(
            self._sim.cfg.mounted, residual=True
        )
        self._terms: Any = None  # sim.dynamics.MomentumTerms while the detector wants them

    @property
    def wants_dynamics(self) -> bool:
        """Whether `next_cycle` computes `momentum` and `beta` (the residual modes)."""
        return self._terms is not None

    def set_dynamics(self, wanted: bool) -> None:
        """Compute (or stop computing) the residual's terms from the perturbed model of
        `sim.dynamics` each cycle (about 35-50 µs a cycle). Loop thread only."""
        if not wanted:
            self._terms = None
        elif self._terms is None:
            from sim.dynamics import DynamicsModel, MomentumTerms, Stance

            mounted = self._sim.cfg.mounted
            # Standing: the right sole is the root, the left one's F/T is compensated.
            stance: Stance | None = None if mounted else "right"
            self._terms = MomentumTerms(DynamicsModel(mounted=mounted), self._dt, stance=stance)

    @property
    def simulator(self) -> Any:
        return self._sim

    @property
    def joints(self) -> tuple[JointSpec, ...]:
        return self._joints

    @property
    def links(self) -> tuple[str, ...]:
        return self._links

    @property
    def model(self) -> Any:
        return self._sim.model

    @property
    def dt(self) -> float:
        return self._dt

    @property
    def motions(self) -> tuple[str, ...]:
        return tuple(self._sim.motions)

    def next_cycle(self) -> SourceCycle:
        s = self._sim.step()
        momentum = beta = None
        if self._terms is not None:
            momentum, beta = self._dynamics_terms(s.q, s.qd, s.q_des)
        # The simulator reuses its buffers between steps: the loop hands these arrays to
        # other threads, so they must be private copies.
        return SourceCycle(
            t=float(s.t),
            q=np.array(s.q, dtype=float),
            qd=np.array(s.qd, dtype=float),
            tau=np.array(s.tau, dtype=float),
            q_des=np.array(s.q_des, dtype=float),
            qpos=self._sim.data.qpos.copy(),
            momentum=momentum,
            beta=beta,
        )

    def _dynamics_terms(
        self, q: np.ndarray, qd: np.ndarray, q_des: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """`(p, beta)` from the measured joints; for the free-standing robot the base state
        (`qpos[:7]`, `qvel[:6]`: what an IMU/state estimator gives) and the soles' ground
        wrench (what the ankle F/T sensors give) come from the simulation."""
        if self._terms.mounted:
            return self._terms.step(q, qd, q_des=q_des)
        from sim.dynamics import sole_wrenches

        d = self._sim.data
        wrench = sole_wrenches(self._sim.model, d)
        return self._terms.step(q, qd, d.qpos[:7], d.qvel[:6], wrench, q_des)

    def launch(self, spec: HitSpec) -> int:
        return int(self._sim.launch(spec))

    def hit_records(self) -> list[dict[str, Any]]:
        # Finished hits no longer change: their dicts are kept, so a long session's history
        # costs nothing while a new hit is followed.
        out = []
        for h in self._sim.hits:
            d = self._finished.get(h.hit_id)
            if d is None:
                d = _jsonable(h.to_dict())
                if d.get("status") in ("done", "missed"):
                    self._finished[h.hit_id] = d
            out.append(d)
        return out

    # Obstacles (issue 13; app/obstacles.py): the pool lives in the simulator.
    def add_obstacle(self, spec: Any) -> int:
        return int(self._sim.add_obstacle(spec))

    def move_obstacle(self, obstacle_id: int, pose: Any) -> None:
        self._sim.move_obstacle(obstacle_id, pose)

    def remove_obstacle(self, obstacle_id: int) -> None:
        self._sim.remove_obstacle(obstacle_id)

    def obstacle_state(self) -> list[dict[str, Any]]:
        return _jsonable(self._sim.obstacles)

    def contact_records(self) -> list[Any]:
        """`sim.contacts.ContactRecord`s, oldest first (open ones still change)."""
        return self._sim.obstacle_contacts

    @property
    def obstacles_active(self) -> bool:
        """An obstacle is in the scene or a contact with one is still open."""
        return bool(self._sim.obstacles_active)

    @property
    def motion(self) -> str:
        """The running motion preset, or "teleop" after joint targets (a plain read: the
        view's thread asks)."""
        return str(self._sim.motion)

    def set_motion(self, name: str) -> None:
        self._sim.set_motion(name)

    def set_targets(self, targets: Mapping[str, float]) -> None:
        self._sim.set_targets(dict(targets))

    def hold(self, names: Sequence[str]) -> None:
        self._sim.hold(list(names))

    def retract(self, names: Sequence[str]) -> None:
        """Hold and back off along the commanded path (the `retract` policy)."""
        self._sim.retract(list(names))

    def resume(self, names: Sequence[str]) -> None:
        self._sim.resume(list(names))

    def close(self) -> None:
        close = getattr(self._sim, "close", None)
        if close is not None:
            close()


def _robot_links(model: Any, joints: Sequence[JointSpec]) -> tuple[str, ...]:
    """The robot's bodies: every body from the root of the monitored joints' tree, no props."""
    import mujoco

    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(model.nbody)]
    ids = {n: i for i, n in enumerate(names) if n}
    robot = {ids[j.link] for j in joints if j.link in ids}
    # The root of the robot is the common ancestor below the world: walk up from one link.
    root = next(iter(robot))
    while model.body_parentid[root] != 0:
        root = int(model.body_parentid[root])
    out = []
    for i, n in enumerate(names):
        b = i
        while b not in (0, root):
            b = int(model.body_parentid[b])
        if b == root and n:
            out.append(n)
    return tuple(out)


def _jsonable(value: Any) -> Any:
    """numpy scalars/arrays and non-finite floats turned into JSON-safe values."""
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value
