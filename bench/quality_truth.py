"""Ground truth of a hit for scoring: its load path and whether any joint can feel it.

Its load path is the aimed link's chain to the pelvis (and the stance legs), together
with the chains of every link the mallet touched: in teleop an arm can be in its way.

A hit is *observable* where some joint's Jᵀ F at contact exceeds its torque
noise: `K_SIGMA` standard deviations of the reading, the level that noise alone
reaches about once per `FA_TARGET_PER_HOUR` hours on some joint (Gaussian, two-sided,
every joint every control cycle: 5.37σ for 29 joints at 125 Hz). A load below it
cannot be told from noise by any detector held to the false-alarm target, even
one with a perfect model: a per-cycle test on that joint must sit at 5.37σ to stay
quiet, and a load at 4.4σ (the campaign's one missed hard hit at 3σ, a chest hit
on the mounted robot felt by the torso yaw alone) crosses it in about one case in
six. The first reports counted loads above 3σ (`K_NOISE`, which noise alone
crosses in 0.27 % of joint-cycles: about 35 000 an hour); the report still gives
recall on those (`HitTruth.load_sigmas`).

F are the forces the hit really exerts, every physics step: each mallet contact's
force (`mj_contactForce`, all 3 components) at its contact point, J that point's
Jacobian (`mujoco.mj_jac`) on the link touched. Jᵀ F is averaged over each control
cycle, the period at which the torque is read (a 1 ms spike inside an 8 ms cycle
moves no reading as far as its peak suggests), and a hit's load on a joint is the
largest cycle mean of |Jᵀ F|. On a free-standing robot the feet carry the load:
the wrench the force puts on the pelvis is shared equally by the two stance legs,
each holding it with its foot fixed (τ_leg = −½ J_footᵀ W, J_foot taken at the
pelvis origin).

(The campaign's first reports took the peak normal force along the direction of
travel at the aim point: near a joint's axis, where a 2 mm lever decides, that
called hits observable that the joint could not feel, and the reverse.)
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from scipy.stats import norm

from detector.scoring import HitTruth
from sim import HitForce, HitRecord, robot
from sim.config import SimConfig
from sim.dynamics import contact_jacobian_torque

#: The false-alarm target of issue 7: at most one per simulated hour.
FA_TARGET_PER_HOUR = 1.0
#: A joint feels a force when |Jᵀ F| exceeds this many standard deviations of its reading:
#: the level Gaussian noise passes once per target interval over every joint and cycle.
K_SIGMA = float(
    norm.isf(0.5 / (len(robot.JOINTS) * 3600.0 / SimConfig().control_dt * FA_TARGET_PER_HOUR))
)
#: The first reports' level (3σ), still reported beside it.
K_NOISE = 3.0


def torque_sigma(cfg: SimConfig) -> np.ndarray:
    """(29,) N·m: standard deviation of each joint's torque reading at rest (Gaussian noise
    of `torque_noise` LSB plus the rounding to one LSB)."""
    lsb = np.array([j.servo_class.torque_lsb for j in robot.JOINTS])
    return lsb * np.sqrt(cfg.torque_noise**2 + 1.0 / 12.0)


class Observer:
    """Computes the joint torques (29,) of a force on a link in a running simulator."""

    def __init__(self, sim) -> None:
        m = sim.model
        self.m, self.d, self.cfg = m, sim.data, sim.cfg
        self.dofs = np.array([m.jnt_dofadr[m.joint(j.name).id] for j in robot.JOINTS])
        self.pelvis = m.body(robot.ROOT_LINK).id
        self.feet = [m.body(n).id for n in ("r_leg_foot_link", "l_leg_foot_link")]
        self._jp = np.zeros((3, m.nv))
        self._jr = np.zeros((3, m.nv))

    def torques(self, link: str, point, force) -> np.ndarray:
        """(29,) N·m: the joint torques of `force` (3,) N at `point` (3,) m on `link`, world
        frame (the stance legs' share included on a free-standing robot)."""
        m, d, jp, jr = self.m, self.d, self._jp, self._jr
        f = np.asarray(force, dtype=float)
        x = np.asarray(point, dtype=float)
        tau = contact_jacobian_torque(m, d, link, x, f)
        if not self.cfg.mounted:
            p = d.xpos[self.pelvis].copy()
            moment = np.cross(x - p, f)
            for foot in self.feet:
                mujoco.mj_jac(m, d, jp, jr, p, foot)
                tau = tau - 0.5 * (jp[:, self.dofs].T @ f + jr[:, self.dofs].T @ moment)
        return tau


class HitLoads:
    """A `Simulator.watch_hit_forces` hook: per hit, the largest control-cycle mean of
    |Jᵀ F| on each joint, (29,) N·m (`peak`)."""

    def __init__(self, sim) -> None:
        self.obs = Observer(sim)
        self.dt, self.substeps = sim.cfg.control_dt, sim.cfg.substeps
        self._cycle: dict[int, tuple[int, np.ndarray]] = {}  # hit id -> (cycle, Σ Jᵀ F)
        self._peak: dict[int, np.ndarray] = {}

    def __call__(self, rec: HitRecord, t0: float, forces: list[HitForce]) -> None:
        tau = np.zeros(len(self.obs.dofs))
        for f in forces:
            tau += self.obs.torques(f.link, f.point, f.force)
        cycle = math.floor(t0 / self.dt + 1e-6)
        held = self._cycle.get(rec.hit_id)
        if held is not None and held[0] == cycle:
            held[1][:] += tau
            return
        self._fold(rec.hit_id)
        self._cycle[rec.hit_id] = (cycle, tau)

    def _fold(self, hit_id: int) -> None:
        held = self._cycle.pop(hit_id, None)
        if held is not None:
            mean = np.abs(held[1]) / self.substeps
            self._peak[hit_id] = np.maximum(self._peak.get(hit_id, 0.0), mean)

    def peak(self, hit_id: int) -> np.ndarray:
        """(29,) N·m; zeros for a hit that exerted nothing (a miss)."""
        self._fold(hit_id)
        return self._peak.get(hit_id, np.zeros(len(self.obs.dofs)))


def hit_truth_arrays(arrays: dict, standing: bool, group: str) -> list[HitTruth]:
    """The `HitTruth`s of a stored run (`bench.quality_runs.simulate` arrays)."""
    cfg = SimConfig(mounted=not standing)
    sigma = torque_sigma(cfg)
    out = []
    for i in range(len(arrays["hit_id"])):
        tc = float(arrays["hit_t_contact"][i])
        link = str(arrays["hit_link"][i])
        load = np.abs(arrays["hit_load"][i])
        sigmas = float((load / sigma).max())
        # The chains of the links the mallet really touched (it can meet an arm in the
        # way of the aimed link): exactly the joints it loaded, Jᵀ F being zero elsewhere.
        touched = frozenset(robot.JOINT_IDS[j] for j in np.flatnonzero(load > 0.0))
        out.append(
            HitTruth(
                hit_id=int(arrays["hit_id"][i]),
                t_contact=None if not np.isfinite(tc) else tc,
                intensity=str(arrays["hit_intensity"][i]),
                observable=sigmas > K_SIGMA,
                load_path=robot.load_path_ids(link, standing) | touched,
                proximal=robot.proximal_joint_id(link),
                link=link,
                group=group,
                load_sigmas=sigmas,
            )
        )
    return out
