"""Ground truth of a hit for scoring: its load path and whether any joint can feel it.

A hit is *observable* where some joint's Jᵀ F at contact exceeds its torque
noise (`K_SIGMA` standard deviations of the reading). F is the hit's peak
contact force along its direction of travel, applied at its aim point; J the
point's Jacobian (`mujoco.mj_jac`) at the end of the first cycle with contact.
On a free-standing robot the feet carry the load: the wrench the force puts on
the pelvis is shared equally by the two stance legs, each holding it with its
foot fixed (τ_leg = −½ J_footᵀ W, J_foot taken at the pelvis origin).
"""

from __future__ import annotations

import mujoco
import numpy as np

from detector.scoring import HitTruth
from sim import robot
from sim.config import SimConfig

#: A joint feels a force when |Jᵀ F| exceeds this many standard deviations of its reading.
K_SIGMA = 3.0


def torque_sigma(cfg: SimConfig) -> np.ndarray:
    """(29,) N·m: standard deviation of each joint's torque reading at rest (Gaussian noise
    of `torque_noise` LSB plus the rounding to one LSB)."""
    lsb = np.array([j.servo_class.torque_lsb for j in robot.JOINTS])
    return lsb * np.sqrt(cfg.torque_noise**2 + 1.0 / 12.0)


class Observer:
    """Computes Jᵀ·direction (N·m per N) for a hit in a running simulator."""

    def __init__(self, sim) -> None:
        m = sim.model
        self.m, self.d, self.cfg = m, sim.data, sim.cfg
        self.dofs = np.array([m.jnt_dofadr[m.joint(j.name).id] for j in robot.JOINTS])
        self.pelvis = m.body(robot.ROOT_LINK).id
        self.feet = [m.body(n).id for n in ("r_leg_foot_link", "l_leg_foot_link")]
        self._jp = np.zeros((3, m.nv))
        self._jr = np.zeros((3, m.nv))

    def per_newton(self, link: str, point, direction) -> np.ndarray:
        """(29,) joint torque per newton of force along `direction` at `point` (world)."""
        m, d, jp, jr = self.m, self.d, self._jp, self._jr
        f = np.asarray(direction, dtype=float)
        x = np.asarray(point, dtype=float)
        mujoco.mj_jac(m, d, jp, jr, x, m.body(link).id)
        tau = jp[:, self.dofs].T @ f
        if not self.cfg.mounted:
            p = d.xpos[self.pelvis].copy()
            moment = np.cross(x - p, f)
            for foot in self.feet:
                mujoco.mj_jac(m, d, jp, jr, p, foot)
                tau = tau - 0.5 * (jp[:, self.dofs].T @ f + jr[:, self.dofs].T @ moment)
        return tau


def hit_truth_arrays(arrays: dict, standing: bool, group: str) -> list[HitTruth]:
    """The `HitTruth`s of a stored run (`bench.quality_runs.simulate` arrays)."""
    cfg = SimConfig(mounted=not standing)
    sigma = torque_sigma(cfg)
    out = []
    for i in range(len(arrays["hit_id"])):
        tc = float(arrays["hit_t_contact"][i])
        link = str(arrays["hit_link"][i])
        jtf = arrays["hit_jt_per_newton"][i] * float(arrays["hit_peak_force"][i])
        out.append(
            HitTruth(
                hit_id=int(arrays["hit_id"][i]),
                t_contact=None if not np.isfinite(tc) else tc,
                intensity=str(arrays["hit_intensity"][i]),
                observable=bool((np.abs(jtf) > K_SIGMA * sigma).any()),
                load_path=robot.load_path_ids(link, standing),
                proximal=robot.proximal_joint_id(link),
                link=link,
                group=group,
            )
        )
    return out
