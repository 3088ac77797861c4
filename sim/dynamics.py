"""Rigid-body dynamics of a *perturbed* model of the humanoid, for model-based detection.

A real robot's dynamic model is never exact. :class:`DynamicsModel` builds the same
kinematic tree as the simulated robot (:func:`sim.model.build_mjcf`, without the mallets)
and perturbs, with a seeded generator, every link's mass and rotational inertia and every
joint's damping and armature by a factor ``1 ± U(lo, hi)`` (default 10-20 %, random sign).
From the measured joint state it computes, per control cycle, the terms of the momentum
balance of the joint DoFs

    ṗ = τ + τ_ext − β,   p = (M(q) q̇)_joints  (N·m·s),
    β = (c(q, q̇) + D q̇ − Ṁ(q) q̇ − τ_ground)_joints  (N·m),

where ``c`` is MuJoCo's bias force (Coriolis, centrifugal, gravity: ``qfrc_bias``), ``D``
the joint damping, ``τ_ground`` the generalized force of the measured sole contact wrenches
(free-standing robot only) and ``Ṁ q̇`` is the directional derivative of ``M(q) q̇`` along
``q̇``, by a central difference over ±``h`` seconds of motion (O(h²), no history needed).
These feed the observer of :mod:`detector.residual` (pure numpy).

Free-standing robot (``mounted=False``): ``p`` and ``β`` of the joint rows depend on the
floating base's pose and twist, which a real robot gets from its IMU/state estimator; here
they come from the simulator's ``qpos[:7]`` / ``qvel[:6]`` (the free joint ``floating_base``;
world position + quaternion, linear + angular velocity in MuJoCo's convention). The feet's
ground reaction is an external force on the leg rows: it is compensated with the sole
contact wrenches a foot force/torque sensor measures (:func:`sole_wrenches`, taken from the
simulator's floor contacts). Without them (``sole_wrench=None``) the leg residuals carry the
ground reaction. ``MomentumTerms(stance="right")`` roots the standing robot at its right
sole instead of the pelvis (see there): hits anywhere then reach the stance leg's joints.

Per-joint arrays are (29,) in :data:`sim.robot.JOINTS` order; vectorised across joints.
One :meth:`DynamicsModel.terms` call costs about 30-40 µs (``python -m bench.residual``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, get_args

import mujoco
import numpy as np

from . import robot
from .config import SimConfig
from .model import build_mjcf

__all__ = [
    "SOLE_BODIES",
    "DynamicsModel",
    "MomentumTerms",
    "PerturbConfig",
    "contact_jacobian_torque",
    "offline_terms",
    "sole_wrenches",
]

#: Bodies whose contact with the floor is the ground reaction (the F/T sensors' feet).
SOLE_BODIES: tuple[str, str] = ("r_leg_foot_link", "l_leg_foot_link")
#: The sole taken as the standing robot's root (`MomentumTerms(stance=...)`).
Stance = Literal["right", "left"]


@dataclass(frozen=True)
class PerturbConfig:
    """How the monitor's model differs from the simulated robot.

    ``seed``: the generator of the perturbation (the model is fixed per seed, whatever the
    simulator's noise seed). ``spread``: (lo, hi), relative size of each factor's deviation,
    drawn uniformly in [lo, hi] with a random sign, per link (mass; one factor for the three
    principal inertias, so they stay physical) and per joint (damping, armature). ``h``: s,
    half-span of the central difference for ``Ṁ q̇``. ``spread=(0, 0)`` gives the exact model.
    """

    seed: int = 0
    spread: tuple[float, float] = (0.1, 0.2)
    h: float = 1e-4

    def __post_init__(self) -> None:
        lo, hi = (float(v) for v in self.spread)
        if not (0 <= lo <= hi < 1):
            raise ValueError(
                f"PerturbConfig.spread must satisfy 0 <= lo <= hi < 1, got {self.spread}"
            )
        if not (isinstance(self.seed, int) and not isinstance(self.seed, bool)):
            raise ValueError(f"PerturbConfig.seed must be an int, got {self.seed!r}")
        if not (0 < float(self.h) <= 0.01):
            raise ValueError(f"PerturbConfig.h must be in (0, 0.01] s, got {self.h!r}")
        object.__setattr__(self, "spread", (lo, hi))


def _robot_mjcf(mounted: bool) -> str:
    """The robot's MJCF without the mallets, obstacle slots, contacts or actuators
    (dynamics only: the robot's own bodies, in the order the perturbation draws them)."""
    root = ET.fromstring(build_mjcf(SimConfig(mounted=mounted, n_mallets=1)))
    world = root.find("worldbody")
    assert world is not None
    for body in list(world.findall("body")):
        if body.get("name", "").startswith(("mallet", "obstacle_")):
            world.remove(body)
    for tag in ("contact", "actuator"):
        el = root.find(tag)
        if el is not None:
            root.remove(el)
    return ET.tostring(root, encoding="unicode")


def _factors(rng: np.random.Generator, n: int, spread: tuple[float, float]) -> np.ndarray:
    size = rng.uniform(spread[0], spread[1], n)
    sign = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    return 1.0 + sign * size


class DynamicsModel:
    """The perturbed model and the per-cycle momentum terms (see the module docstring).

    Not thread-safe (one ``MjData``): one instance per thread.
    """

    def __init__(self, mounted: bool = True, perturb: PerturbConfig | None = None) -> None:
        self.mounted = bool(mounted)
        self.perturb = perturb = perturb or PerturbConfig()
        m = self.model = mujoco.MjModel.from_xml_string(_robot_mjcf(self.mounted))
        rng = np.random.default_rng(perturb.seed)
        bodies = np.flatnonzero(m.body_mass > 0)
        #: Factors applied, for the record: body id -> mass / inertia factor; joint damping,
        #: armature factors in JOINTS order.
        self.mass_factor = _factors(rng, len(bodies), perturb.spread)
        self.inertia_factor = _factors(rng, len(bodies), perturb.spread)
        m.body_mass[bodies] *= self.mass_factor
        m.body_inertia[bodies] *= self.inertia_factor[:, None]
        jids = [m.joint(j.name).id for j in robot.JOINTS]
        self._qadr = np.array([m.jnt_qposadr[i] for i in jids])
        self._dadr = np.array([m.jnt_dofadr[i] for i in jids])
        self.damping_factor = _factors(rng, len(jids), perturb.spread)
        self.armature_factor = _factors(rng, len(jids), perturb.spread)
        m.dof_damping[self._dadr] *= self.damping_factor
        m.dof_armature[self._dadr] *= self.armature_factor
        self.data = mujoco.MjData(m)
        mujoco.mj_setConst(m, self.data)
        self.n = len(jids)
        self._damping = m.dof_damping.copy()
        self._sole_ids = [m.body(b).id for b in SOLE_BODIES]
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))
        self._vec = np.zeros(m.nv)
        self._qpos = np.zeros(m.nq)
        self._qpos_h = np.zeros(m.nq)
        self._res = np.zeros(m.nv)
        self._res2 = np.zeros(m.nv)
        self._bias = np.zeros(m.nv)

    @property
    def nv(self) -> int:
        return int(self.model.nv)

    def _set_state(self, q: np.ndarray, qd: np.ndarray, base: Any) -> None:
        d = self.data
        if not self.mounted:
            if base is None or base[0] is None or base[1] is None:
                raise ValueError(
                    "base_qpos and base_qvel are needed for the free-standing robot "
                    "(mounted=False): the floating base's pose (7,) and twist (6,)"
                )
            bq, bv = base
            d.qpos[:7] = bq
            d.qvel[:6] = bv
        d.qpos[self._qadr] = q
        d.qvel[self._dadr] = qd

    def _mulM_at(self, qpos: np.ndarray, vec: np.ndarray, out: np.ndarray) -> None:
        """out = M(qpos) vec (positions only: kinematics + composite inertia)."""
        m, d = self.model, self.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_crb(m, d)
        mujoco.mj_mulM(m, d, out, vec)

    def terms(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        base_qpos: np.ndarray | None = None,
        base_qvel: np.ndarray | None = None,
        sole_wrench: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(p, beta)`` of the joints, (29,) each, N·m·s and N·m, for one cycle.

        ``q`` rad, ``qd`` rad/s: (29,) measured joint state. ``base_qpos`` (7,),
        ``base_qvel`` (6,): the floating base (free-standing robot only). ``sole_wrench``
        (2, 6): world-frame force (N) and torque (N·m, about each sole body's origin) of
        the ground on the right and left sole (:func:`sole_wrenches`); free-standing only.
        Non-finite inputs give non-finite outputs (the observer treats them as faults).
        """
        full = self.full_terms(q, qd, base_qpos, base_qvel, sole_wrench)
        if full is None:
            nan = np.full(self.n, np.nan)
            return nan, nan.copy()
        p, beta = full
        return p[self._dadr], beta[self._dadr]

    def full_terms(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        base_qpos: np.ndarray | None = None,
        base_qvel: np.ndarray | None = None,
        sole_wrench: np.ndarray | None = None,
        skip_sole: int | None = None,
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """``(p, beta)`` over every DoF (nv,) (base rows first when free-standing), or None
        for non-finite input; as :meth:`terms`, with sole ``skip_sole`` (0 right, 1 left)
        left out of the ground compensation. Leaves the model's kinematics at the state."""
        m, d = self.model, self.data
        self._set_state(q, qd, None if self.mounted else (base_qpos, base_qvel))
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            return None
        qvel = self._vec
        qvel[:] = d.qvel
        qpos = self._qpos
        qpos[:] = d.qpos
        # Ṁ q̇ by a central difference of M(q) q̇ along the motion.
        h = self.perturb.h
        self._qpos_h[:] = qpos
        mujoco.mj_integratePos(m, self._qpos_h, qvel, h)
        self._mulM_at(self._qpos_h, qvel, self._res)
        self._qpos_h[:] = qpos
        mujoco.mj_integratePos(m, self._qpos_h, qvel, -h)
        self._mulM_at(self._qpos_h, qvel, self._res2)
        mdot_qd = (self._res - self._res2) / (2 * h)
        # p and the bias at the state itself (kinematics left at qpos for the Jacobians).
        self._mulM_at(qpos, qvel, self._res)
        mujoco.mj_comVel(m, d)
        mujoco.mj_rne(m, d, 0, self._bias)
        beta = self._bias + self._damping * qvel - mdot_qd
        if sole_wrench is not None and not self.mounted:
            w = np.asarray(sole_wrench, dtype=float).reshape(2, 6)
            for i, (body, (f, tq)) in enumerate(zip(self._sole_ids, w.reshape(2, 2, 3))):
                if i == skip_sole:
                    continue
                mujoco.mj_jacBody(m, d, self._jacp, self._jacr, body)
                beta -= self._jacp.T @ f + self._jacr.T @ tq
        return self._res.copy(), beta

    def sole_jacobian(self, sole: int) -> np.ndarray:
        """(6, nv) Jacobian (linear; angular) of sole ``sole`` (0 right, 1 left) at the
        kinematics of the last :meth:`full_terms` call."""
        mujoco.mj_jacBody(self.model, self.data, self._jacp, self._jacr, self._sole_ids[sole])
        return np.vstack([self._jacp, self._jacr])

    @property
    def dof_index(self) -> np.ndarray:
        """(29,) DoF address of each joint (JOINTS order) in the model's nv rows."""
        return self._dadr

    def full_mass_matrix(self) -> np.ndarray:
        """(nv, nv) M at the state of the last :meth:`terms` call (for inspection/tests)."""
        out = np.zeros((self.nv, self.nv))
        mujoco.mj_fullM(self.model, out, self.data.qM)
        return out


class MomentumTerms:
    """Streaming ``(p_k, β_k)`` for the observer, one control cycle at a time.

    ``β_k`` is the mean of β over the cycle (k−1, k] (trapezoid of the model's β at both
    ends) minus the **servo-lag term**: the position servo's force is not constant over a
    cycle (its set-point steps at the cycle's start, then the joint catches up), so the
    reading at the cycle's end differs from the cycle's mean torque by about

        kp·(q_k − q_{k−1})/2 − kv·((q_k − q_{k−1})/dt − q̇_k)

    (PD law, trapezoid on q; kp, kv the servo's gains, firmware settings known exactly).
    Folding it into β lets the observer use the measured torque of the cycle alone:
    ``ṗ ≈ τ_k + τ_ext − β_k``. On the exact model with true signals this term cuts the
    balance's error during motions from 5-7 N·m to 0.5-0.7 N·m (squat, wave).
    The first cycle (and the one after a non-finite cycle) has no previous sample: its β is
    the model's β at the cycle's end, without the servo-lag term.

    ``stance`` ("right" / "left", free-standing robot only): that sole is taken as the
    robot's root, like a mounted pelvis. Its ground wrench is not measured but inferred
    from the floating base's rows (no actuator there: their residual is the ground's
    wrench on the stance sole, plus any hit's), and its effect ``J_{s,j}ᵀ F`` is removed
    from the joints; the other sole's F/T wrench is compensated. The joints then see a hit
    through the chain to the stance sole, stance leg included: a medium chest hit gives
    36-52 N·m at the stance knee and ankle (contact-free 1-2.6 N·m), where the
    pelvis-rooted residual gives ~1 N·m.
    """

    def __init__(
        self,
        dynamics: DynamicsModel | None = None,
        dt: float = 0.008,
        servo_lag: bool = True,
        stance: Stance | None = None,
    ) -> None:
        self.dynamics = dynamics or DynamicsModel()
        self.dt = float(dt)
        self.servo_lag = bool(servo_lag)
        if stance is not None and (stance not in get_args(Stance) or self.dynamics.mounted):
            raise ValueError(
                f"stance must be one of {get_args(Stance)} on the free-standing robot, "
                f"got {stance!r} (mounted={self.dynamics.mounted})"
            )
        self.stance = stance
        self._prev_full: tuple[np.ndarray, np.ndarray] | None = None
        self._kp = np.array([j.servo_class.kp for j in robot.JOINTS])
        self._kv = np.array([j.servo_class.kv for j in robot.JOINTS])
        self._limit = np.array([j.servo_class.torque_limit for j in robot.JOINTS])
        self._prev_beta: np.ndarray | None = None
        self._prev_q: np.ndarray | None = None

    @property
    def mounted(self) -> bool:
        return self.dynamics.mounted

    def reset(self) -> None:
        self._prev_beta = self._prev_q = None
        self._prev_full = None

    def step(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        base_qpos: np.ndarray | None = None,
        base_qvel: np.ndarray | None = None,
        sole_wrench: np.ndarray | None = None,
        q_des: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(p_k, β_k)``, (29,) each (N·m·s, N·m); arguments as :meth:`DynamicsModel.terms`.

        ``q_des`` (29,) rad, the cycle's set-point: with it the servo-lag term is taken
        between the servo's torque-limited forces (a servo pinned at its limit has no lag);
        without it, the unclipped PD law (wrong by up to kp·|Δq|/2 while saturated)."""
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        correction = None
        if self.stance is None:
            p, beta_end = self.dynamics.terms(q, qd, base_qpos, base_qvel, sole_wrench)
        else:
            p, beta_end, correction = self._stance_terms(q, qd, base_qpos, base_qvel, sole_wrench)
        prev_b, prev_q = self._prev_beta, self._prev_q
        if np.isfinite(beta_end).all() and np.isfinite(q).all():
            self._prev_beta, self._prev_q = beta_end, q.copy()
        else:
            self._prev_beta = self._prev_q = None
        if prev_b is None or prev_q is None:
            return p, beta_end
        beta = 0.5 * (beta_end + prev_b)
        if correction is not None:
            beta -= correction
        if self.servo_lag:
            beta -= self._lag(q, prev_q, qd, q_des)
        return p, beta

    def _lag(
        self, q: np.ndarray, prev_q: np.ndarray, qd: np.ndarray, q_des: np.ndarray | None
    ) -> np.ndarray:
        """The servo-lag term (class docstring), `(..., 29)` arrays of consecutive cycles'
        `q` and the previous ones' `prev_q` (one cycle or a whole run: the same bits)."""
        dq = q - prev_q
        if q_des is None:
            return self._kp * (0.5 * dq) - self._kv * (dq / self.dt - qd)
        lim = self._limit
        end = self._kp * (q_des - q) - self._kv * qd
        mean = self._kp * (q_des - q + 0.5 * dq) - self._kv * (dq / self.dt)
        return np.minimum(np.maximum(mean, -lim), lim) - np.minimum(np.maximum(end, -lim), lim)

    def run(
        self, q: np.ndarray, qd: np.ndarray, beta_end: np.ndarray, q_des: np.ndarray | None
    ) -> np.ndarray:
        """`β` of a whole run, `(T, 29)`, from a fresh state: what `step` gives cycle by
        cycle (stance None) from the model's end-of-cycle `beta_end` (`DynamicsModel.terms`)
        and the joints' `q`, `qd`, `q_des` `(T, 29)`, as whole-array operations."""
        if self.stance is not None:
            raise ValueError("run() is for a pelvis-rooted model (stance None)")
        beta = beta_end.copy()
        ok = np.isfinite(beta_end).all(axis=1) & np.isfinite(q).all(axis=1)
        has = np.flatnonzero(ok[:-1]) + 1  # cycles whose previous cycle was kept
        if len(has):
            b = 0.5 * (beta_end[has] + beta_end[has - 1])
            if self.servo_lag:
                b -= self._lag(q[has], q[has - 1], qd[has], None if q_des is None else q_des[has])
            beta[has] = b
        if len(q):  # the state `step` would be left in
            last = len(q) - 1
            kept = bool(ok[last])
            self._prev_beta = beta_end[last].copy() if kept else None
            self._prev_q = q[last].copy() if kept else None
        return beta

    def _stance_terms(self, q, qd, base_qpos, base_qvel, sole_wrench):
        """Joint `(p, β_end, correction)` with the stance sole as the robot's root: the base
        rows' residual `e_b = Δp_b/dt + β̄_b` (no actuator there) is taken for the stance
        sole's unknown ground wrench `F = J_{s,b}⁻ᵀ e_b`, and `J_{s,j}ᵀ F` is removed from
        the joints (`correction`, None on a first cycle)."""
        dyn = self.dynamics
        sole = get_args(Stance).index(self.stance)
        full = dyn.full_terms(q, qd, base_qpos, base_qvel, sole_wrench, skip_sole=sole)
        idx = dyn.dof_index
        if full is None:
            self._prev_full = None
            nan = np.full(dyn.n, np.nan)
            return nan, nan.copy(), None
        p_full, b_full = full
        prev, self._prev_full = self._prev_full, (p_full, b_full)
        if prev is None:
            return p_full[idx], b_full[idx], None
        jac = dyn.sole_jacobian(sole)
        e_base = (p_full[:6] - prev[0][:6]) / self.dt + 0.5 * (b_full[:6] + prev[1][:6])
        force = np.linalg.solve(jac[:, :6].T, e_base)
        return p_full[idx], b_full[idx], jac[:, idx].T @ force


def sole_wrenches(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """(2, 6) ground wrench on the right and left sole now: world force (N), torque (N·m)
    about the sole body's origin; what ankle F/T sensors give (here from the floor contacts
    of the simulation ``model``/``data``). Zeros for the mounted robot (no floor contact)."""
    out = np.zeros((2, 6))
    if data.ncon == 0:
        return out
    floor = model.geom("floor").id
    soles = [model.body(b).id for b in SOLE_BODIES]
    f6 = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        g1, g2 = int(c.geom[0]), int(c.geom[1])
        if floor not in (g1, g2):
            continue
        other = g2 if g1 == floor else g1
        body = int(model.geom_bodyid[other])
        if body not in soles:
            continue
        mujoco.mj_contactForce(model, data, i, f6)
        frame = c.frame.reshape(3, 3)  # rows: contact normal, tangents (world)
        force = frame.T @ f6[:3]  # on geom2, from geom1
        if g2 != other:  # the sole is geom1: it receives the opposite force
            force = -force
        k = soles.index(body)
        out[k, :3] += force
        out[k, 3:] += np.cross(c.pos - data.xpos[body], force)
    return out


def contact_jacobian_torque(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    body: str | int,
    point: np.ndarray,
    force: np.ndarray,
) -> np.ndarray:
    """Jᵀ F on the 29 joints (N·m, :data:`sim.robot.JOINTS` order): the joint torques a
    world-frame ``force`` (3,) N at world ``point`` (3,) m on ``body`` produces. Uses the
    kinematics of ``data`` as they are (call after a step or ``mj_forward``)."""
    bid = model.body(body).id if isinstance(body, str) else int(body)
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jac(model, data, jacp, None, np.asarray(point, dtype=float), bid)
    dadr = [model.jnt_dofadr[model.joint(j.name).id] for j in robot.JOINTS]
    return (jacp.T @ np.asarray(force, dtype=float))[dadr]


def offline_terms(
    source: Any,
    *,
    mounted: bool | None = None,
    perturb: PerturbConfig | None = None,
    model: DynamicsModel | None = None,
    dt: float = 0.008,
    servo_lag: bool = True,
    stance: Stance | Literal["auto"] | None = "auto",
) -> tuple[np.ndarray, np.ndarray]:
    """``(p, beta)``, (T, 29) each, over a whole run.

    ``source``: a mapping (or object with attributes) holding ``q`` and ``qd`` (T, 29) in
    JOINTS order, optionally ``q_des`` (T, 29) (recommended: the servo-lag term then knows
    when a servo is pinned at its torque limit), and for the free-standing robot ``qpos``
    (T, nq_sim) (the simulator's generalized positions, whose first 7 entries are the
    base) or ``base_qpos`` (T, 7), plus ``base_qvel`` (T, 6) and optionally
    ``sole_wrench`` (T, 2, 6). A list of :class:`sim.simulator.Sample` is not enough for
    the free-standing robot (no base state).
    ``mounted`` defaults to: no base state given. One MuJoCo pass per cycle (~35 µs).
    ``stance``: the standing robot's root sole (:class:`MomentumTerms`); "auto" = "right"
    for the free-standing robot when ``sole_wrench`` is given, else None.
    Gives exactly what :class:`MomentumTerms` gives cycle by cycle (same model, same order).
    """

    def get(name: str) -> Any:
        if isinstance(source, Mapping):
            return source.get(name)
        return getattr(source, name, None)

    q = np.asarray(get("q"), dtype=float)
    qd = np.asarray(get("qd"), dtype=float)
    if q.ndim != 2 or q.shape != qd.shape or q.shape[1] != len(robot.JOINTS):
        raise ValueError(f"q and qd must be (T, {len(robot.JOINTS)}), got {q.shape}, {qd.shape}")
    base_q = get("base_qpos")
    if base_q is None and get("qpos") is not None:
        base_q = np.asarray(get("qpos"))[:, :7]
    base_v = get("base_qvel")
    if mounted is None:
        mounted = base_q is None
    dyn = model or DynamicsModel(mounted=mounted, perturb=perturb)
    if dyn.mounted != mounted:
        raise ValueError(f"model.mounted={dyn.mounted} but mounted={mounted}")
    if not mounted and (base_q is None or base_v is None):
        raise ValueError("the free-standing robot needs base_qpos (or qpos) and base_qvel")
    sole = get("sole_wrench")
    q_des = get("q_des")
    if stance == "auto":
        stance = "right" if not mounted and sole is not None else None
    terms = MomentumTerms(dyn, dt=dt, servo_lag=servo_lag, stance=stance)
    T = len(q)
    p = np.empty((T, dyn.n))
    beta = np.empty((T, dyn.n))

    Opt = np.ndarray | None

    def state(k: int) -> tuple[np.ndarray, np.ndarray, Opt, Opt, Opt]:
        """Cycle `k`'s joint state, base state and sole wrench (None where absent)."""
        free = not mounted
        return (
            q[k],
            qd[k],
            base_q[k] if free else None,
            base_v[k] if free else None,
            sole[k] if free and sole is not None else None,
        )

    if stance is None:  # the model per cycle, the rest on whole arrays (a third faster)
        for k in range(T):
            p[k], beta[k] = dyn.terms(*state(k))
        q_des_arr = None if q_des is None else np.asarray(q_des, dtype=float)
        return p, terms.run(q, qd, beta, q_des_arr)
    for k in range(T):
        p[k], beta[k] = terms.step(*state(k), None if q_des is None else q_des[k])
    return p, beta
