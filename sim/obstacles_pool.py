"""Obstacles at run time: puts `ObstacleSpec`s into the model's slots and follows contacts.

Owned by one `Simulator` and called from its thread. `add` configures a free slot (geom
sizes and bounding radii, the anchor's mass, the skin springs' stiffness and damping) and
switches the chosen shape's collisions on; `move` re-poses it; `remove` parks it again.
Every control cycle `start_cycle` pins fixed obstacles back onto their pose; every physics
step `after_step` accounts the robot-obstacle contact forces into `sim.contacts` records.
See sim/obstacles_model.py for the slot's bodies and why the compliance is a spring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from . import robot
from .contacts import (
    FORCE_EPS,
    GAP,
    MAX_CONTACT_RECORDS,
    MAX_TRACE,
    STOP_SPEED,
    ContactRecord,
)
from .obstacles import MAX_OBSTACLES, REGIONS, ObstaclePose, ObstacleSpec
from .obstacles_model import SHAPE_GEOMS, SKIN_MASS, slot_names, slot_park
from .obstacles_overlap import MAX_OVERLAP, ObstacleOverlapError, deepest_overlap

__all__ = [
    "FIXED_MASS",
    "ObstacleCapacityError",
    "ObstacleOverlapError",
    "ObstaclePool",
    "PlacedObstacle",
]

#: kg of a fixed obstacle's anchor: with the pinning every cycle it does not move measurably.
FIXED_MASS = 1000.0
#: Damping ratio of the skin springs: the tissue's losses, and what keeps the stiff springs
#: calm at a 1 ms physics step.
SKIN_DAMPING_RATIO = 0.5
#: s: a free obstacle's recoil decays with this time constant (the rest of the body).
FREE_SETTLE = 0.3


class ObstacleCapacityError(ValueError):
    """Every obstacle slot is in use; remove one first."""


@dataclass
class PlacedObstacle:
    """An obstacle in slot `slot` since session time `t_added` (s)."""

    obstacle_id: int
    slot: int
    spec: ObstacleSpec
    t_added: float


class ObstaclePool:
    """The model's obstacle slots and the ground truth of their contacts with the robot."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, control_dt: float) -> None:
        self.m, self.d, self.control_dt = model, data, control_dt
        m = model
        self.n_slots = sum(
            1
            for k in range(MAX_OBSTACLES)
            if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, slot_names(k)[0]) >= 0
        )
        self._anchor = np.array([m.body(slot_names(k)[0]).id for k in range(self.n_slots)])
        self._skin = np.array([m.body(slot_names(k)[1]).id for k in range(self.n_slots)])
        free = [m.joint(f"{slot_names(k)[0]}_free").id for k in range(self.n_slots)]
        self._qadr = np.array([m.jnt_qposadr[j] for j in free])
        self._vadr = np.array([m.jnt_dofadr[j] for j in free])
        slides = [
            [m.joint(f"{slot_names(k)[0]}_s{a}").id for a in "xyz"] for k in range(self.n_slots)
        ]
        self._slide_j = np.array(slides)
        self._slide_q = np.array([[m.jnt_qposadr[j] for j in row] for row in slides])
        self._slide_v = np.array([[m.jnt_dofadr[j] for j in row] for row in slides])
        self._geom = {
            s: np.array([m.geom(f"{slot_names(k)[0]}_{s}").id for k in range(self.n_slots)])
            for s in SHAPE_GEOMS
        }
        self._slot_of_geom = np.full(m.ngeom, -1)
        for ids in self._geom.values():
            self._slot_of_geom[ids] = np.arange(self.n_slots)
        link_ids = {m.body(name).id: name for name in robot.LINKS}
        self._link_of_body = {b: n for b, n in link_ids.items()}
        self._is_robot_body = np.zeros(m.nbody, dtype=bool)
        self._is_robot_body[list(link_ids)] = True
        self._robot_geoms = np.flatnonzero(
            self._is_robot_body[m.geom_bodyid] & (m.geom_contype > 0)
        )
        # Which joints move each link: any of them held means the link's motion is held.
        self._moved_by: dict[str, np.ndarray] = {}
        for name in robot.LINKS:
            chain = robot.chain_links(name)
            jids = [j.id for j in (robot.joint_by_link(x) for x in chain) if j is not None]
            mask = np.zeros(len(robot.JOINTS), dtype=bool)
            for jid in jids:
                mask[robot.JOINT_IDS.index(jid)] = True
            self._moved_by[name] = mask
        self.placed: dict[int, PlacedObstacle] = {}
        self.records: list[ContactRecord] = []
        self._open: dict[tuple[int, str], ContactRecord] = {}
        self._cycle_peak: dict[int, float] = {}
        self._next_id = 1
        self._next_contact = 1
        self._force6 = np.zeros(6)
        self._vel6 = np.zeros(6)
        self._held = np.zeros(len(robot.JOINTS), dtype=bool)
        self._hold_since: float | None = None
        # The skins' bounding volumes hold the largest shape (body frame, m): a size can then
        # change at run time without recomputing the volume hierarchy.
        for b in self._skin:
            a, n = m.body_bvhadr[b], m.body_bvhnum[b]
            if a >= 0:
                m.bvh_aabb[a : a + n] = (0.0, 0.0, 0.0, 1.0, 1.0, 1.0)
        for k in range(self.n_slots):
            self._park(k)

    # ---------------------------------------------------------------- the scene
    @property
    def active(self) -> bool:
        """True while an obstacle is in the scene or a contact is still open."""
        return bool(self.placed) or bool(self._open)

    def add(self, spec: ObstacleSpec, now: float) -> int:
        """Put `spec` into a free slot; its obstacle id. `ObstacleCapacityError` when full."""
        used = {p.slot for p in self.placed.values()}
        free = next((k for k in range(self.n_slots) if k not in used), None)
        if free is None:
            raise ObstacleCapacityError(
                f"obstacles: all {self.n_slots} slots are in use; remove one first"
            )
        oid = self._next_id
        self._configure(free, spec)
        self._pose(free, spec.position, spec.quat)
        try:
            self._check_clear(free, spec.shape)
        except ObstacleOverlapError:
            self._park(free)
            raise
        self.placed[oid] = PlacedObstacle(oid, free, spec, float(now))
        self._next_id += 1
        return oid

    def move(self, obstacle_id: int, pose: ObstaclePose) -> None:
        p = self._get(obstacle_id)
        d, k = self.d, p.slot
        # Its whole state before (the skin's slide may be pressed in: restored as it was).
        qs = np.r_[self._qadr[k] : self._qadr[k] + 7, self._slide_q[k]]
        vs = np.r_[self._vadr[k] : self._vadr[k] + 6, self._slide_v[k]]
        q0, v0 = d.qpos[qs].copy(), d.qvel[vs].copy()
        self._pose(k, pose.position, pose.quat)
        try:
            self._check_clear(k, p.spec.shape)
        except ObstacleOverlapError:
            d.qpos[qs], d.qvel[vs] = q0, v0
            mujoco.mj_kinematics(self.m, d)
            raise
        p.spec = p.spec.with_pose(pose)

    def _check_clear(self, k: int, shape: str) -> None:
        """`ObstacleOverlapError` (naming the link) when slot `k`'s obstacle, as posed now,
        overlaps a link by more than `MAX_OVERLAP`."""
        g, depth = deepest_overlap(self.m, self.d, int(self._geom[shape][k]), self._robot_geoms)
        if depth > MAX_OVERLAP:
            link = self._link_of_body.get(int(self.m.geom_bodyid[g]), "a link")
            raise ObstacleOverlapError(
                f"position: the {shape} would be {1000 * depth:.0f} mm inside {link} (at most "
                f"{1000 * MAX_OVERLAP:.0f} mm): place it clear of the robot, or move it in"
            )

    def remove(self, obstacle_id: int) -> None:
        p = self._get(obstacle_id)
        del self.placed[obstacle_id]
        self._park(p.slot)
        for key in [k for k in self._open if k[0] == obstacle_id]:
            rec = self._open.pop(key)
            rec.t_end = round(rec.t_last + self.m.opt.timestep, 9)

    def _get(self, obstacle_id: int) -> PlacedObstacle:
        p = self.placed.get(obstacle_id)
        if p is None:
            known = ", ".join(str(i) for i in self.placed) or "none"
            raise KeyError(f"id: no obstacle {obstacle_id!r:.20}; obstacles: {known}")
        return p

    def pose_now(self, obstacle_id: int) -> tuple[np.ndarray, np.ndarray]:
        """Where obstacle `obstacle_id`'s surface is now: position (3,) m, quat (4,) wxyz."""
        p = self._get(obstacle_id)
        b = self._skin[p.slot]
        return self.d.xpos[b].copy(), self.d.xquat[b].copy()

    def state(self) -> list[dict]:
        """JSON-able obstacle dicts (`GET /api/obstacles`), pose now, oldest first."""
        touching = {k[0] for k in self._open}
        out = []
        for p in self.placed.values():
            pos, quat = self.pose_now(p.obstacle_id)
            region = REGIONS[p.spec.region]
            out.append(
                {
                    "id": p.obstacle_id,
                    **p.spec.to_dict(),
                    "position": [float(v) for v in pos],
                    "quat": [float(v) for v in quat],
                    "placed_position": list(p.spec.position),
                    "placed_quat": list(p.spec.quat),
                    "stiffness": region.stiffness,
                    "limit_transient": region.transient_limit,
                    "limit_quasi_static": region.quasi_static_limit,
                    "limit": p.spec.limit,
                    "in_contact": p.obstacle_id in touching,
                    "t_added": p.t_added,
                }
            )
        return out

    # ---------------------------------------------------------------- slot set-up
    def _configure(self, k: int, spec: ObstacleSpec) -> None:
        m = self.m
        region = REGIONS[spec.region]
        for shape, ids in self._geom.items():
            g = ids[k]
            on = shape == spec.shape
            m.geom_contype[g] = 1 if on else 0
            m.geom_conaffinity[g] = 0
            if not on:
                continue
            if shape == "box":
                half = np.asarray(spec.size) / 2
                m.geom_size[g] = half
                m.geom_rbound[g] = float(np.linalg.norm(half))
                ext = half
            elif shape == "sphere":
                r = spec.size[0] / 2
                m.geom_size[g] = (r, 0.0, 0.0)
                m.geom_rbound[g] = r
                ext = np.array([r, r, r])
            else:
                r, half_len = spec.size[0] / 2, max((spec.size[1] - spec.size[0]) / 2, 1e-4)
                m.geom_size[g] = (r, half_len, 0.0)
                m.geom_rbound[g] = r + half_len
                ext = np.array([r, r, r + half_len])
            m.geom_aabb[g] = np.concatenate([np.zeros(3), ext])
        # The broad phase skips bodies whose geoms all have contype 0 (a per-body summary).
        m.body_contype[self._skin[k]] = 1
        anchor = self._anchor[k]
        if spec.mount == "fixed":
            mass = FIXED_MASS
        else:
            mass = max(region.effective_mass - SKIN_MASS, 0.1)
        m.body_mass[anchor] = mass
        # A solid sphere of the obstacle's size: a plausible rotational inertia.
        r = max(spec.bounding_radius(), 0.02)
        m.body_inertia[anchor] = 0.4 * mass * r * r
        va = self._vadr[k]
        m.dof_damping[va : va + 3] = mass / FREE_SETTLE
        m.dof_damping[va + 3 : va + 6] = 0.4 * mass * r * r / FREE_SETTLE
        stiffness = region.stiffness
        m.jnt_stiffness[self._slide_j[k]] = stiffness
        m.dof_damping[self._slide_v[k]] = 2 * SKIN_DAMPING_RATIO * math.sqrt(stiffness * SKIN_MASS)

    def _pose(self, k: int, position, quat) -> None:
        d = self.d
        qa, va = self._qadr[k], self._vadr[k]
        d.qpos[qa : qa + 3] = position
        d.qpos[qa + 3 : qa + 7] = quat
        d.qvel[va : va + 6] = 0.0
        d.qpos[self._slide_q[k]] = 0.0
        d.qvel[self._slide_v[k]] = 0.0
        mujoco.mj_kinematics(self.m, d)  # poses readable at once, before the next step

    def _park(self, k: int) -> None:
        m = self.m
        for ids in self._geom.values():
            m.geom_contype[ids[k]] = 0
            m.geom_conaffinity[ids[k]] = 0
        m.body_contype[self._skin[k]] = 0
        va = self._vadr[k]
        m.body_mass[self._anchor[k]] = 1.0
        m.body_inertia[self._anchor[k]] = 0.01
        m.dof_damping[va : va + 6] = 0.0
        m.jnt_stiffness[self._slide_j[k]] = 1000.0
        m.dof_damping[self._slide_v[k]] = 10.0
        self._pose(k, slot_park(k), (1.0, 0.0, 0.0, 0.0))

    # ---------------------------------------------------------------- running
    def start_cycle(self, now: float) -> None:
        """Pin fixed obstacles back on their pose (a cycle boundary at session time `now`)."""
        d = self.d
        for p in self.placed.values():
            if p.spec.mount != "fixed":
                continue
            qa, va = self._qadr[p.slot], self._vadr[p.slot]
            d.qpos[qa : qa + 3] = p.spec.position
            d.qpos[qa + 3 : qa + 7] = p.spec.quat
            d.qvel[va : va + 6] = 0.0
        self._cycle_peak.clear()

    def after_step(self, t0: float) -> None:
        """Account the physics step that started at session time `t0` (s)."""
        m, d = self.m, self.d
        if d.ncon:
            pairs = d.contact.geom[: d.ncon]
            slots = self._slot_of_geom[pairs]
            touching = slots >= 0
            # count_nonzero first: most steps no contact involves an obstacle (cheap to see).
            if np.count_nonzero(touching):
                rows = np.flatnonzero(touching.any(axis=1))
            else:
                rows = np.zeros(0, dtype=int)
        else:
            rows = np.zeros(0, dtype=int)
        if rows.size == 0 and not self._open:
            return  # no obstacle touches anything and no contact is open: nothing to account
        dt = m.opt.timestep
        forces: dict[tuple[int, str], tuple[float, int, np.ndarray]] = {}
        by_slot = {p.slot: p for p in self.placed.values()}
        for r in rows:
            g1, g2 = int(pairs[r, 0]), int(pairs[r, 1])
            k = int(slots[r, 0] if slots[r, 0] >= 0 else slots[r, 1])
            other = g2 if slots[r, 0] >= 0 else g1
            body = int(m.geom_bodyid[other])
            p = by_slot.get(k)
            if p is None or not self._is_robot_body[body]:
                continue
            mujoco.mj_contactForce(m, d, int(r), self._force6)
            f = max(float(self._force6[0]), 0.0)
            if f <= FORCE_EPS:
                continue
            key = (p.obstacle_id, self._link_of_body[body])
            total, first, moment = forces.get(key, (0.0, int(r), np.zeros(3)))
            forces[key] = (total + f, first, moment + f * d.contact.pos[r])
        for key, (f, row, moment) in forces.items():
            rec = self._open.get(key)
            if rec is None:
                rec = self._start(key, t0, row)
            rec.t_last = t0
            rec.impulse += f * dt
            if f > rec.peak_force:
                rec.peak_force, rec.t_peak = f, t0
                rec.point = tuple(float(v) for v in moment / f)  # force-weighted
            self._cycle_peak[rec.contact_id] = max(self._cycle_peak.get(rec.contact_id, 0.0), f)
            p = self.placed[key[0]]
            delta = float(np.linalg.norm(d.qpos[self._slide_q[p.slot]]))
            if delta > rec.max_compression:
                rec.max_compression = delta
                rec.energy = 0.5 * rec.stiffness * delta * delta
        for key, rec in list(self._open.items()):
            if rec.t_stopped is None:
                start = rec.t_reaction if rec.t_reaction is not None else rec.t_contact
                if t0 >= start and self._link_speed(rec.link) < STOP_SPEED:
                    rec.t_stopped = t0
            if key not in forces and t0 - rec.t_last >= GAP:
                rec.t_end = round(rec.t_last + dt, 9)
                del self._open[key]

    def end_cycle(self) -> None:
        """Close the control cycle: the force trace gets its largest force per open contact."""
        for rec in self._open.values():
            if len(rec.trace) < MAX_TRACE:
                rec.trace.append(self._cycle_peak.get(rec.contact_id, 0.0))

    def note_hold(self, held: np.ndarray, now: float) -> None:
        """The joints held from session time `now` on ((29,) bool, `robot.JOINTS` order)."""
        newly = held & ~self._held
        self._held = held.copy()
        if not held.any():
            return
        for rec in self._open.values():
            if rec.t_reaction is None and (newly & self._moved_by[rec.link]).any():
                rec.t_reaction = now

    def _start(self, key: tuple[int, str], t0: float, row: int) -> ContactRecord:
        p = self.placed[key[0]]
        region = REGIONS[p.spec.region]
        rec = ContactRecord(
            contact_id=self._next_contact,
            obstacle_id=p.obstacle_id,
            link=key[1],
            region=p.spec.region,
            mount=p.spec.mount,
            stiffness=region.stiffness,
            limit=region.limit(p.spec.mount),
            t_contact=t0,
            approach_speed=self._approach_speed(key[1], row),
            trace_t0=math.floor(t0 / self.control_dt + 1e-9) * self.control_dt,
            cycle_dt=self.control_dt,
        )
        if (self._held & self._moved_by[key[1]]).any():
            rec.t_reaction = t0  # already held when it touched
        self._next_contact += 1
        self._open[key] = rec
        self.records.append(rec)
        if len(self.records) > MAX_CONTACT_RECORDS:
            drop = next((i for i, r in enumerate(self.records) if not r.open), None)
            if drop is not None:
                del self.records[drop]
        return rec

    def _point_velocity(self, link: str, point: np.ndarray) -> np.ndarray:
        m, d = self.m, self.d
        b = m.body(link).id
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, b, self._vel6, 0)
        return self._vel6[3:] + np.cross(self._vel6[:3], point - d.xpos[b])

    def _approach_speed(self, link: str, row: int) -> float:
        c = self.d.contact[row]
        v = self._point_velocity(link, np.asarray(c.pos))
        return float(abs(np.dot(v, np.asarray(c.frame[:3]))))

    def _link_speed(self, link: str) -> float:
        b = self.m.body(link).id
        return float(np.linalg.norm(self._point_velocity(link, self.d.xpos[b])))
