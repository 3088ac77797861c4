"""Virtual hits: a rubber mallet head flown into a link, or a force pulse, with ground truth.

Mallet mode: a free body (the Stanley 51-104 head: rubber cylinder, 0.5 kg, 64 mm face)
starts :data:`STANDOFF` m before the point and flies along ``direction`` at ``speed`` (gravity
compensated: a straight swing). Every physics step while it is out, the normal forces of all
its contacts (``mj_contactForce``) are summed: ``t_contact`` is the first step with contact,
``peak_force`` the largest sum, ``impulse`` the sum integrated over time. Once contact has
ended (3 steps without contact) its collisions are switched off, so it cannot strike twice,
and it is parked again 0.1 s later. A mallet that meets nothing within 0.5 s is a miss.

Pulse mode: a half-sine force along ``direction`` at ``point`` (fixed on the link), with the
given impulse and duration, applied through ``xfrc_applied``; its samples are normalised so
the applied impulse is exact. Ground truth is the applied force.

Intensities (mallet speed in m/s; pulse impulse in N·s) and what they measure (docs/sim.md):
see :data:`INTENSITY_SPEED`, :data:`INTENSITY_IMPULSE`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import mujoco
import numpy as np

from . import model as _model
from ._geometry import frame_from_z, mat_to_quat
from .config import SimConfig
from .hitspec import DEFAULT_INTENSITY, HitMode, Intensity
from .robot import LINKS

HitStatus = Literal["pending", "flying", "contact", "done", "missed"]

INTENSITY_SPEED: dict[Intensity, float] = {"light": 1.0, "medium": 2.0, "hard": 4.0}
INTENSITY_IMPULSE: dict[Intensity, float] = {"light": 0.6, "medium": 1.2, "hard": 2.4}


def intensity_of(hit: Mapping[str, Any]) -> str | None:
    """The preset a recorded hit (`GET /api/hits` object) was: the intensity it names, else
    the one its mallet speed (mode "mallet") or pulse impulse matches; None for a hit
    given by speed or impulse alone."""
    if hit.get("intensity"):
        return str(hit["intensity"])
    table, value = (
        (INTENSITY_SPEED, hit.get("speed"))
        if hit.get("mode") == "mallet"
        else (INTENSITY_IMPULSE, hit.get("target_impulse"))
    )
    for name, preset in table.items():
        if isinstance(value, int | float) and math.isclose(value, preset, rel_tol=1e-9):
            return name
    return None


STANDOFF = 0.03  # m between the face and the point at launch
#: m of free space the mallet's head must have at launch; where it would start inside or
#: against a link (a click on a link beside another, seen along the camera's ray), it
#: starts farther back along its line, in steps of CLEAR_STEP, up to CLEAR_MAX: a head
#: launched interpenetrating a link is thrown out with kilonewtons (false ground truth).
#: m a given hit point may lie outside its link's bounding spheres (farther, the mallet
#: would fly past the link and the hit be recorded as missed).
MAX_POINT_GAP = 0.05
CLEARANCE = 0.002
CLEAR_STEP = 0.01
CLEAR_MAX = 0.3
MISS_AFTER = 0.5  # s
CONTACT_GAP_STEPS = 3
LEAVE_TIME = 0.1  # s of flight after contact before parking
MAX_CONTACT = 0.2  # s: a mallet still touching after this is withdrawn
#: Hits waiting for launch or a free mallet: each is looked at every cycle, so their number
#: is what a client could otherwise grow without end.
MAX_PENDING_HITS = 16
#: s ahead of session time a hit may be planned.
HIT_HORIZON = 60.0
#: Ground-truth records kept (the oldest finished ones go first).
MAX_HIT_RECORDS = 1000


@dataclass(frozen=True)
class HitForce:
    """A hit's force on a link during one physics step: ``point`` (3,) and ``force`` (3,)
    in the world frame (m, N: the force on the link)."""

    link: str
    point: np.ndarray
    force: np.ndarray


#: Called after every physics step in which a hit acts, with the step's start time (s of
#: the session clock) and its forces; the step's kinematics are still in `MjData`.
HitForceHook = Callable[["HitRecord", float, list[HitForce]], None]


class HitCapacityError(ValueError):
    """Too many hits are waiting; try again once some have flown."""


@dataclass
class HitRecord:
    """Ground truth of one hit. Times in s of the session clock; ``point`` and ``direction``
    (3,) in the world frame at launch (m, unit); ``peak_force`` N; ``impulse`` N·s.
    ``t_contact``/``t_end`` are None until contact starts/ends (and stay None for a miss)."""

    hit_id: int
    link: str
    mode: HitMode
    point: tuple[float, float, float]
    direction: tuple[float, float, float]
    speed: float | None
    t_request: float
    duration: float | None = None
    target_impulse: float | None = None  # pulse mode: the impulse asked for (N·s)
    t_launch: float | None = None
    t_contact: float | None = None
    t_end: float | None = None
    peak_force: float = 0.0
    impulse: float = 0.0
    status: HitStatus = "pending"
    contact_links: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        """JSON-able dict (lists and plain floats)."""
        return {
            "hit_id": self.hit_id,
            "link": self.link,
            "mode": self.mode,
            "point": [float(v) for v in self.point],
            "direction": [float(v) for v in self.direction],
            "speed": self.speed,
            "duration": self.duration,
            "target_impulse": self.target_impulse,
            "t": self.t_request,
            "t_request": self.t_request,
            "t_launch": self.t_launch,
            "t_contact": self.t_contact,
            "t_end": self.t_end,
            "peak_force": float(self.peak_force),
            "impulse": float(self.impulse),
            "status": self.status,
            "contact_links": list(self.contact_links),
        }


@dataclass
class _Flight:
    record: HitRecord
    mallet: int | None  # index into the mallet pool; None for a pulse
    forces: np.ndarray | None = None  # pulse samples (N), one per physics step
    step: int = 0
    gap_steps: int = 0
    last_contact: float | None = None
    leave_at: float | None = None
    body: int = -1
    local_point: np.ndarray | None = None
    applied: HitForce | None = None  # pulse: this step's force


def _vector(value, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float).reshape(3)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 numbers (world frame, m), got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return arr


_NONE: tuple[float, list[str], list[HitForce]] = (0.0, [], [])


class HitManager:
    """Plans, launches and follows hits inside one simulator (owns the mallet pool)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, cfg: SimConfig) -> None:
        self.m, self.d, self.cfg = model, data, cfg
        self.records: list[HitRecord] = []
        self.pending: list[HitRecord] = []
        self.flights: list[_Flight] = []
        self.mallet_names = names = _model.mallet_names(cfg)
        self.mallet_body = [model.body(n).id for n in names]
        self.mallet_geom = np.array([model.geom(f"{n}_head").id for n in names])
        self.mallet_qadr = [model.jnt_qposadr[model.body_jntadr[b]] for b in self.mallet_body]
        self.mallet_vadr = [model.jnt_dofadr[model.body_jntadr[b]] for b in self.mallet_body]
        self.mallet_busy = [False] * len(names)
        self.parked_qpos = [
            np.concatenate([_model.park_position(i), [1.0, 0, 0, 0]]) for i in range(len(names))
        ]
        self._geom_link = [
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[g]) or ""
            for g in range(model.ngeom)
        ]
        # What a head can strike (the robot's links): checked for clearance at launch.
        self._struck = np.flatnonzero((model.geom_conaffinity & 2) != 0)
        self._force6 = np.zeros(6)
        self._pulse_bodies: set[int] = set()
        self._next_id = 1
        self._reaim: dict[int, object] = {}
        #: Ground truth of where the forces act (`Simulator.watch_hit_forces`); None: off.
        self.force_hook: HitForceHook | None = None
        for i in range(len(names)):
            self._park(i)

    # ----------------------------------------------------------------- planning
    def plan(
        self,
        link: str,
        now: float,
        intensity: Intensity | None = DEFAULT_INTENSITY,
        speed: float | None = None,
        impulse: float | None = None,
        point=None,
        direction=None,
        mode: HitMode = "mallet",
        at: float | None = None,
        duration: float | None = None,
    ) -> HitRecord:
        if not isinstance(link, str) or link not in LINKS:
            raise ValueError(f"unknown link {link!r:.80}; links: {', '.join(LINKS)}")
        if len(self.pending) >= MAX_PENDING_HITS:
            raise HitCapacityError(
                f"{len(self.pending)} hits are already waiting (at most {MAX_PENDING_HITS})"
            )
        if at is not None and isinstance(at, int | float) and at > now + HIT_HORIZON:
            raise ValueError(
                f"at: {float(at):.6g} s is more than {HIT_HORIZON:g} s ahead of session time "
                f"{now:.3f} s"
            )
        body = self.m.body(link).id
        geoms = self._link_geoms(body)
        if len(geoms) == 0:
            raise ValueError(f"link: {link!r} has no collision geometry to hit")
        if mode not in ("mallet", "pulse"):
            raise ValueError(f"mode must be 'mallet' or 'pulse', got {mode!r}")
        if speed is not None and impulse is not None:
            raise ValueError("give speed or impulse, not both")
        if speed is not None and mode == "pulse":
            raise ValueError("speed applies to mode='mallet'; a pulse takes impulse=")
        for name, v in (("speed", speed), ("impulse", impulse), ("duration", duration)):
            if v is not None and not (
                isinstance(v, int | float) and math.isfinite(v) and 0 < v <= 50
            ):
                raise ValueError(f"{name} must be a number in (0, 50], got {v!r}")
        if speed is None and impulse is None:
            if intensity not in INTENSITY_SPEED:
                raise ValueError(
                    f"intensity must be one of {tuple(INTENSITY_SPEED)}, got {intensity!r}"
                )
            if mode == "mallet":
                speed = INTENSITY_SPEED[intensity]
            else:
                impulse = INTENSITY_IMPULSE[intensity]
        if mode == "mallet" and speed is None:
            assert impulse is not None  # given, or set from the intensity above
            speed = float(impulse) / _model.MALLET_MASS  # impulse sets the head's momentum
        if at is not None and not (isinstance(at, int | float) and math.isfinite(at)):
            raise ValueError(f"at must be a session time in s, got {at!r}")
        pnt, vec = self._aim(body, geoms, point, direction)
        rec = HitRecord(
            hit_id=self._next_id,
            link=link,
            mode=mode,
            point=tuple(pnt),
            direction=tuple(vec),
            speed=None if mode == "pulse" or speed is None else float(speed),
            t_request=max(float(now), float(at)) if at is not None else float(now),
            duration=(duration or self.cfg.pulse_duration) if mode == "pulse" else None,
            target_impulse=float(impulse) if mode == "pulse" and impulse is not None else None,
        )
        if point is None and rec.t_request > now:
            # Aimed again at launch: the link may have moved by then.
            self._reaim[rec.hit_id] = direction
        self._next_id += 1
        self.records.append(rec)
        self.pending.append(rec)
        if len(self.records) > MAX_HIT_RECORDS:
            waiting = {id(r) for r in self.pending} | {id(f.record) for f in self.flights}
            drop = next((i for i, r in enumerate(self.records) if id(r) not in waiting), None)
            if drop is not None:
                del self.records[drop]
        return rec

    def _link_geoms(self, body: int) -> np.ndarray:
        m = self.m
        return np.flatnonzero((m.geom_bodyid == body) & (m.geom_group == 0))

    def _aim(self, body: int, geoms: np.ndarray, point, direction) -> tuple[np.ndarray, np.ndarray]:
        """Point on the link's surface and unit direction into it (world frame)."""
        d = self.d
        vol = np.prod(self.m.geom_size[geoms], axis=1)
        centre = d.geom_xpos[geoms[np.argmax(vol)]].copy()
        if direction is not None:
            vec = _vector(direction, "direction")
            norm = np.linalg.norm(vec)
            if norm < 1e-9:
                raise ValueError("direction must not be zero")
            vec = vec / norm
        if point is not None:
            pnt = _vector(point, "point")
            # How far outside the link's bounding spheres (a point on its surface: 0).
            gap = float(
                np.min(np.linalg.norm(d.geom_xpos[geoms] - pnt, axis=1) - self.m.geom_rbound[geoms])
            )
            if gap > MAX_POINT_GAP:
                name = mujoco.mj_id2name(self.m, mujoco.mjtObj.mjOBJ_BODY, body)
                raise ValueError(
                    f"point: {gap:.3g} m away from {name} (at most {MAX_POINT_GAP:g} m): give a "
                    "point on the link (world frame, m), or none to let the mallet aim"
                )
            if direction is None:
                vec = centre - pnt
                if np.linalg.norm(vec) < 1e-6:
                    vec = self._candidates(centre)[0]
                vec = vec / np.linalg.norm(vec)
            return pnt, vec
        candidates = [vec] if direction is not None else self._candidates(centre)
        for cand in candidates:
            hit = self._ray_to_link(centre, cand, body)
            if hit is not None:
                return hit, cand
        # Occluded from every side tried: aim at the link's own surface regardless.
        cand = candidates[0]
        origin = centre - 2.0 * cand
        dists = [
            mujoco.mju_rayGeom(
                d.geom_xpos[g],
                d.geom_xmat[g],
                self.m.geom_size[g],
                origin,
                cand,
                int(self.m.geom_type[g]),
            )
            for g in geoms
        ]
        dists = [x for x in dists if x >= 0]
        return (origin + cand * min(dists) if dists else centre), cand

    def _candidates(self, centre: np.ndarray) -> list[np.ndarray]:
        """Directions into the link, best first: inwards towards the torso's vertical axis,
        then from the front, the sides, behind, above and below."""
        axis = self.d.xpos[self.m.body("pelvis_link").id]
        out = []
        radial = centre[:2] - axis[:2]
        if np.linalg.norm(radial) > 0.05:
            out.append(np.array([-radial[0], -radial[1], 0.0]) / np.linalg.norm(radial))
        for v in ((-1, 0, 0), (0, 1, 0), (0, -1, 0), (1, 0, 0), (0, 0, -1), (0, 0, 1)):
            out.append(np.array(v, dtype=float))
        return out

    def _ray_to_link(self, centre: np.ndarray, vec: np.ndarray, body: int) -> np.ndarray | None:
        origin = centre - 2.0 * vec
        gid = np.array([-1], dtype=np.int32)
        group = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)
        dist = mujoco.mj_ray(self.m, self.d, origin, vec, group, 1, -1, gid)
        if dist < 0 or gid[0] < 0 or self.m.geom_bodyid[gid[0]] != body:
            return None
        return origin + dist * vec

    # ----------------------------------------------------------------- running
    @property
    def active(self) -> bool:
        return bool(self.flights)

    def start_cycle(self, now: float) -> None:
        """Launch the pending hits that are due (at a control-cycle boundary)."""
        for rec in list(self.pending):
            if rec.t_request > now + 1e-9:
                continue
            if rec.hit_id in self._reaim:
                body = self.m.body(rec.link).id
                pnt, vec = self._aim(
                    body, self._link_geoms(body), None, self._reaim.pop(rec.hit_id)
                )
                rec.point, rec.direction = tuple(pnt), tuple(vec)
            if rec.mode == "pulse":
                self.pending.remove(rec)
                self._launch_pulse(rec, now)
                continue
            free = next((i for i, busy in enumerate(self.mallet_busy) if not busy), None)
            if free is None:
                break  # waits for a mallet to come back
            self.pending.remove(rec)
            self._launch_mallet(rec, free, now)

    def _launch_mallet(self, rec: HitRecord, index: int, now: float) -> None:
        m, d = self.m, self.d
        vec = np.asarray(rec.direction)
        start = np.asarray(rec.point) - vec * (_model.MALLET_HALF_LENGTH + STANDOFF)
        qa, va = self.mallet_qadr[index], self.mallet_vadr[index]
        d.qpos[qa + 3 : qa + 7] = mat_to_quat(frame_from_z(vec))
        d.qpos[qa : qa + 3] = self._clear_start(index, start, vec)
        d.qvel[va : va + 3] = rec.speed * vec
        d.qvel[va + 3 : va + 6] = 0.0
        m.geom_contype[self.mallet_geom[index]] = 2
        self.mallet_busy[index] = True
        rec.t_launch, rec.status = now, "flying"
        self.flights.append(_Flight(rec, index))

    def _clear_start(self, index: int, start: np.ndarray, vec: np.ndarray) -> np.ndarray:
        """The launch position (world, m) nearest `start` on the line back along `vec`
        where mallet `index`'s head (oriented already) is `CLEARANCE` clear of every
        link; `start` moved back by at most `CLEAR_MAX`."""
        m, d = self.m, self.d
        qa, g = self.mallet_qadr[index], int(self.mallet_geom[index])
        pos = start
        for back in np.arange(0.0, CLEAR_MAX + 1e-9, CLEAR_STEP):
            pos = start - back * vec
            d.qpos[qa : qa + 3] = pos
            mujoco.mj_kinematics(m, d)  # the head's pose there (the robot's is unchanged)
            near = self._struck[
                np.linalg.norm(d.geom_xpos[self._struck] - d.geom_xpos[g], axis=1)
                < m.geom_rbound[self._struck] + m.geom_rbound[g] + CLEARANCE
            ]
            if all(mujoco.mj_geomDistance(m, d, g, int(o), CLEARANCE, None) >= CLEARANCE
                   for o in near):  # fmt: skip
                return pos
        return pos

    def _launch_pulse(self, rec: HitRecord, now: float) -> None:
        dt = self.m.opt.timestep
        n = max(1, round(rec.duration / dt))
        w = np.sin(math.pi * (np.arange(n) + 0.5) / n)
        forces = rec.target_impulse * w / (w.sum() * dt)
        body = self.m.body(rec.link).id
        rot = self.d.xmat[body].reshape(3, 3)
        local = rot.T @ (np.asarray(rec.point) - self.d.xpos[body])
        rec.t_launch, rec.status = now, "flying"
        self.flights.append(_Flight(rec, None, forces=forces, body=body, local_point=local))

    def before_step(self) -> None:
        """Set this step's pulse forces (xfrc_applied) on the links being pushed."""
        d = self.d
        for b in self._pulse_bodies:
            d.xfrc_applied[b] = 0.0
        self._pulse_bodies.clear()
        for f in self.flights:
            if f.forces is None or f.step >= len(f.forces):
                continue
            rot = d.xmat[f.body].reshape(3, 3)
            point = d.xpos[f.body] + rot @ f.local_point
            force = f.forces[f.step] * np.asarray(f.record.direction)
            f.applied = HitForce(f.record.link, point, force)
            d.xfrc_applied[f.body, :3] += force
            d.xfrc_applied[f.body, 3:] += np.cross(point - d.xipos[f.body], force)
            self._pulse_bodies.add(f.body)

    def after_step(self, t0: float) -> None:
        """Account the step that started at session time ``t0``."""
        dt = self.m.opt.timestep
        forces = self._mallet_forces()
        done = []
        for f in self.flights:
            rec = f.record
            if f.forces is not None:  # pulse
                if f.step < len(f.forces):
                    if rec.t_contact is None:
                        rec.t_contact, rec.status = t0, "contact"
                    rec.peak_force = max(rec.peak_force, float(f.forces[f.step]))
                    rec.impulse += float(f.forces[f.step]) * dt
                    if rec.link not in rec.contact_links:
                        rec.contact_links.append(rec.link)
                    if self.force_hook is not None and f.applied is not None:
                        self.force_hook(rec, t0, [f.applied])
                f.step += 1
                if f.step >= len(f.forces):
                    rec.t_end, rec.status = round(t0 + dt, 9), "done"
                    done.append(f)
                continue
            total, links, acting = forces.get(f.mallet if f.mallet is not None else -1, _NONE)
            if f.leave_at is not None:
                if t0 >= f.leave_at:
                    done.append(f)
                continue
            if total > 0.0:
                if rec.t_contact is None:
                    rec.t_contact, rec.status = t0, "contact"
                rec.peak_force = max(rec.peak_force, total)
                rec.impulse += total * dt
                f.last_contact, f.gap_steps = t0, 0
                if self.force_hook is not None:
                    self.force_hook(rec, t0, acting)
                for name in links:
                    if name not in rec.contact_links:
                        rec.contact_links.append(name)
                if t0 - rec.t_contact > MAX_CONTACT:
                    self._withdraw(f, t0 + dt)
            elif rec.t_contact is not None:
                f.gap_steps += 1
                if f.gap_steps >= CONTACT_GAP_STEPS:
                    last = f.last_contact if f.last_contact is not None else t0
                    self._withdraw(f, last + dt)
            elif rec.t_launch is not None and t0 - rec.t_launch > MISS_AFTER:
                rec.status = "missed"
                done.append(f)
        for f in done:
            self.flights.remove(f)
            if f.mallet is not None:
                self._park(f.mallet)
        if not self.flights:
            for b in self._pulse_bodies:
                self.d.xfrc_applied[b] = 0.0
            self._pulse_bodies.clear()

    def _withdraw(self, f: _Flight, t_end: float) -> None:
        t_end = round(t_end, 9)  # session times to the ns, as the simulator's clock
        f.record.t_end, f.record.status = t_end, "done"
        self.m.geom_contype[self.mallet_geom[f.mallet]] = 0
        f.leave_at = t_end + LEAVE_TIME

    def _mallet_forces(self) -> dict[int, tuple[float, list[str], list[HitForce]]]:
        """Per busy mallet index: summed contact normal force (N), the links touched and,
        while a `force_hook` listens, each contact's force on its link."""
        d = self.d
        if d.ncon == 0:
            return {}
        pairs = d.contact.geom[: d.ncon]
        out: dict[int, tuple[float, list[str], list[HitForce]]] = {}
        for idx, g in enumerate(self.mallet_geom):
            if not self.mallet_busy[idx]:
                continue
            rows = np.flatnonzero((pairs[:, 0] == g) | (pairs[:, 1] == g))
            if len(rows) == 0:
                continue
            total, links, acting = 0.0, [], []
            for r in rows:
                mujoco.mj_contactForce(self.m, d, int(r), self._force6)
                total += self._force6[0]
                other = pairs[r, 1] if pairs[r, 0] == g else pairs[r, 0]
                links.append(self._geom_link[other])
                if self.force_hook is not None:
                    # The contact frame's rows are its axes; the force is geom1's on geom2.
                    world = d.contact.frame[r].reshape(3, 3).T @ self._force6[:3]
                    on_link = world if pairs[r, 0] == g else -world
                    acting.append(HitForce(links[-1], d.contact.pos[r].copy(), on_link))
            out[idx] = (max(total, 0.0), links, acting)
        return out

    def _park(self, index: int) -> None:
        qa, va = self.mallet_qadr[index], self.mallet_vadr[index]
        self.d.qpos[qa : qa + 7] = self.parked_qpos[index]
        self.d.qvel[va : va + 6] = 0.0
        self.m.geom_contype[self.mallet_geom[index]] = 0
        self.mallet_busy[index] = False
