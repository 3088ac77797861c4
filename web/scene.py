"""The robot in the viser scene, drawn from the MuJoCo model.

One scene frame per body (named by link, world frame), its geoms as viser
primitives beneath it. Poses come from `qpos` through this module's own
`MjData` and `mj_kinematics`, never from the control loop's data.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeAlias, TypedDict

import mujoco
import numpy as np
import trimesh
import viser

from sim.obstacles_model import OBSTACLE_GROUP

from .colors import IMPACT_COLOR, MALLET_COLOR, PALETTE, STATES, color_of

MALLET = "mallet"  # free mallet bodies are named mallet, mallet_1, ...
_G = mujoco.mjtGeom
# What `_geom_handle` draws a geom as (each has `color` and `on_click`).
GeomHandle: TypeAlias = (
    viser.MeshHandle | viser.BoxHandle | viser.IcosphereHandle | viser.CylinderHandle
)


class _Pose(TypedDict):
    """Keyword arguments placing a geom in its body frame (m, wxyz quaternion)."""

    position: tuple[float, float, float]
    wxyz: tuple[float, float, float, float]
    cast_shadow: bool
    receive_shadow: bool


@dataclass(frozen=True)
class Pick:
    """Where a click ray meets the robot: body name, point (3,) and unit
    direction (3,), world frame, m."""

    body: str
    point: tuple[float, float, float] | None
    direction: tuple[float, float, float]


_SPHERE = trimesh.creation.icosphere(subdivisions=3)
ROUNDNESS = 0.3  # superellipsoid exponent of the link shapes: 0 box, 1 ellipsoid
HEADS = ("head_p_link",)  # drawn as an ellipsoid with a visor, so the head reads as one


def rounded_box(half: np.ndarray, roundness: float = ROUNDNESS) -> trimesh.Trimesh:
    """A box with rounded edges and corners filling half-sizes `half` (3,) m: a
    superellipsoid, each unit-sphere vertex mapped by sign(u)·|u|^roundness."""
    u = np.asarray(_SPHERE.vertices)
    v = np.sign(u) * np.abs(u) ** roundness * np.asarray(half, float)
    return trimesh.Trimesh(v, _SPHERE.faces, process=False)


def _geom_handle(
    scene: viser.SceneApi, name: str, m: mujoco.MjModel, g: int, robot: bool
) -> GeomHandle | None:
    """A viser primitive for geom `g`, posed in its body frame (None if not drawable).
    Robot boxes are drawn rounded along their real dimensions (the collision model
    stays the box)."""
    kind, size = int(m.geom_type[g]), m.geom_size[g]
    # No shadows: they multiply render passes, and software WebGL crawls with them.
    p, q = m.geom_pos[g], m.geom_quat[g]
    pose: _Pose = {
        "position": (float(p[0]), float(p[1]), float(p[2])),
        "wxyz": (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
        "cast_shadow": False,
        "receive_shadow": False,
    }
    color = PALETTE["normal"]
    if kind == _G.mjGEOM_BOX and robot:
        is_head = m.body(int(m.geom_bodyid[g])).name in HEADS
        mesh = rounded_box(size, 1.0 if is_head else ROUNDNESS)
        return scene.add_mesh_simple(
            name,
            np.asarray(mesh.vertices, np.float32),
            np.asarray(mesh.faces, np.uint32),
            color=color,
            flat_shading=False,
            **pose,
        )
    if kind == _G.mjGEOM_BOX:
        dims = (float(2 * size[0]), float(2 * size[1]), float(2 * size[2]))
        return scene.add_box(name, color=color, dimensions=dims, **pose)
    if kind == _G.mjGEOM_SPHERE:
        return scene.add_icosphere(name, radius=float(size[0]), color=color, **pose)
    if kind == _G.mjGEOM_CYLINDER:
        return scene.add_cylinder(
            name, radius=float(size[0]), height=float(2 * size[1]), color=color, **pose
        )
    if kind == _G.mjGEOM_CAPSULE:
        mesh = trimesh.creation.capsule(height=float(2 * size[1]), radius=float(size[0]))
    elif kind == _G.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=2)
        mesh.apply_scale(size)
    elif kind == _G.mjGEOM_MESH:
        mid = int(m.geom_dataid[g])
        v0, nv = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
        f0, nf = int(m.mesh_faceadr[mid]), int(m.mesh_facenum[mid])
        mesh = trimesh.Trimesh(m.mesh_vert[v0 : v0 + nv], m.mesh_face[f0 : f0 + nf])
    else:  # planes, height fields: the floor is drawn as a grid instead
        return None
    return scene.add_mesh_simple(
        name,
        np.asarray(mesh.vertices, np.float32),
        np.asarray(mesh.faces, np.uint32),
        color=color,
        flat_shading=kind != _G.mjGEOM_CAPSULE,
        **pose,
    )


def _park_of(body: str) -> np.ndarray:
    """World position (m) where mallet body `body` ("mallet", "mallet_1", ...) parks."""
    from sim.model import park_position

    tail = body[len(MALLET) :].lstrip("_")
    return park_position(int(tail) if tail.isdigit() else 0)


#: Impact markers drawn at most at once (kept ones included): the oldest go first.
MAX_IMPACTS = 20


class RobotScene:
    """Scene nodes of every non-world body; thread-safe pose, colour and pick.

    Clicks on any robot geom call `on_click(event, body_name)`; the mallet is
    drawn but not clickable.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        model: mujoco.MjModel,
        on_click: Callable[[viser.SceneNodePointerEvent, str], None],
    ) -> None:
        self._m = model
        self._d = mujoco.MjData(model)
        self._lock = threading.Lock()
        names = [model.body(b).name for b in range(model.nbody)]
        self.body_names = names
        self._mallets = {b for b, n in enumerate(names) if n.startswith(MALLET)}
        robot_geoms = [
            g
            for g in range(model.ngeom)
            if model.geom_bodyid[g] != 0
            and model.geom_bodyid[g] not in self._mallets
            and model.geom_group[g] != OBSTACLE_GROUP
        ]
        # mj_ray sees only the groups robot geoms live in (not mallets, obstacles, the floor).
        self._ray_groups = np.zeros(6, dtype=np.uint8)
        for g in robot_geoms:
            grp = int(model.geom_group[g])
            if 0 <= grp < 6:
                self._ray_groups[grp] = 1
        self._frames: list[viser.FrameHandle | None] = [None] * model.nbody
        self._geoms: list[list[GeomHandle]] = [[] for _ in range(model.nbody)]
        self._codes = np.full(model.nbody, -1)
        self._sent_pos = np.full((model.nbody, 3), np.inf)
        self._sent_quat = np.full((model.nbody, 4), np.inf)
        server.scene.configure_default_lights(enabled=True, cast_shadow=False)
        server.scene.add_grid("/floor", width=4.0, height=4.0, cell_size=0.25)
        for b in range(1, model.nbody):
            self._frames[b] = server.scene.add_frame(f"/robot/{names[b]}", show_axes=False)
        for g in range(model.ngeom):
            b = int(model.geom_bodyid[g])
            if b == 0 or model.geom_rgba[g][3] == 0:
                continue
            h = _geom_handle(
                server.scene, f"/robot/{names[b]}/g{g}", model, g, b not in self._mallets
            )
            if h is None:
                continue
            if b in self._mallets:
                h.color = MALLET_COLOR
            else:

                def clicked(ev: viser.SceneNodePointerEvent[Any], _b: str = names[b]) -> None:
                    on_click(ev, _b)

                h.on_click(clicked)
            self._geoms[b].append(h)

        self._add_visors(server, model)
        # Parked mallets wait 4 m behind the robot: hidden there, shown in flight.
        self._park = {b: _park_of(names[b]) for b in self._mallets}
        self._mallet_shown = {b: True for b in self._mallets}
        self._server = server
        # hit_id (None if a hit has none) → (wall time, handles)
        self._impacts: dict[int | None, tuple[float, list[viser.SceneNodeHandle]]] = {}
        self._labels: list[viser.LabelHandle] | None = None  # made on first show_labels(True)

    def _add_visors(self, server: viser.ViserServer, m: mujoco.MjModel) -> None:
        """A dark visor on the front (+x) of each head geom: the face, seen from afar."""
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            if m.body(b).name not in HEADS or int(m.geom_type[g]) != _G.mjGEOM_BOX:
                continue
            sx, sy, sz = (float(v) for v in m.geom_size[g])
            if sx * sy * sz < 1e-5:  # the neck plate, not the head
                continue
            visor = rounded_box(np.array([0.01, 0.75 * sy, 0.3 * sz]), 0.5)
            pos = np.asarray(m.geom_pos[g]) + np.array([0.92 * sx, 0.0, 0.15 * sz])
            server.scene.add_mesh_simple(
                f"/robot/{m.body(b).name}/visor{g}",
                np.asarray(visor.vertices, np.float32),
                np.asarray(visor.faces, np.uint32),
                color=(40, 45, 60),
                flat_shading=False,
                position=tuple(pos),
                cast_shadow=False,
                receive_shadow=False,
            )

    def show_impacts(self, hits: Sequence[Mapping[str, Any]], now: float, hold: float) -> None:
        """An orange sphere at each new hit's contact point, sized by its peak force, and
        the mallet's approach path, kept `hold` s of wall time `now` after contact ended."""
        for h in list(hits)[-10:]:
            hid: int | None = h.get("hit_id")
            if hid in self._impacts or h.get("t_end") is None or not h.get("point"):
                continue
            p = np.asarray(h["point"], float)
            d = np.asarray(h.get("direction") or (1.0, 0.0, 0.0), float)
            d = d / (np.linalg.norm(d) or 1.0)
            force = float(h.get("peak_force") or 0.0)
            radius = float(np.clip(0.012 + 0.0025 * np.sqrt(force), 0.015, 0.08))
            sc = self._server.scene
            ball = sc.add_icosphere(
                f"/impacts/{hid}/point",
                radius=radius,
                color=IMPACT_COLOR,
                position=tuple(p),
                cast_shadow=False,
                receive_shadow=False,
            )
            path = sc.add_line_segments(
                f"/impacts/{hid}/path",
                points=np.array([[p - 0.45 * d, p]], np.float32),
                colors=np.array(MALLET_COLOR, np.uint8),
                thickness=0.008,
            )
            drawn: list[viser.SceneNodeHandle] = [ball, path]
            self._impacts[hid] = (now, drawn)
        for hid, (t0, handles) in list(self._impacts.items()):
            if now - t0 > hold and handles:
                for x in handles:
                    x.remove()
                self._impacts[hid] = (t0, [])  # remembered: never drawn twice
        drawn_ids = self.shown_impacts()
        for hid in drawn_ids[: max(0, len(drawn_ids) - MAX_IMPACTS)]:  # the oldest go
            t0, handles = self._impacts[hid]
            for x in handles:
                x.remove()
            self._impacts[hid] = (t0, [])
        if len(self._impacts) > 500:
            for hid in list(self._impacts)[:250]:
                if not self._impacts[hid][1]:
                    del self._impacts[hid]

    def shown_impacts(self) -> list[int]:
        """IDs of the hits whose impact marker is drawn, oldest first."""
        return [hid for hid, (_, handles) in self._impacts.items() if handles and hid is not None]

    def clear_impacts(self) -> None:
        """Remove every impact marker (the hits stay remembered: none is drawn again)."""
        for hid, (t0, handles) in list(self._impacts.items()):
            for x in handles:
                x.remove()
            self._impacts[hid] = (t0, [])

    def show_labels(self, on: bool, names: dict[str, str]) -> None:
        """Show (or hide) a label on each link: `names` maps link → text, e.g.
        "r_arm_sh_p2 · ID 5" (viser scenes have no hover, so names are shown on demand)."""
        labels = self._labels
        if labels is None:
            if not on:
                return
            labels = self._labels = []
            m = self._m
            for b, body in enumerate(self.body_names):
                if body not in names:
                    continue
                geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b]
                at: np.ndarray = (
                    m.geom_pos[max(geoms, key=lambda g: float(np.prod(m.geom_size[g])))]
                    if geoms
                    else np.zeros(3)
                )
                labels.append(
                    self._server.scene.add_label(
                        f"/robot/{body}/label",
                        names[body],
                        position=(float(at[0]), float(at[1]), float(at[2])),
                        font_screen_scale=0.7,
                        anchor="center-left",
                    )
                )
        for h in labels:
            h.visible = on

    def link_index(self, links: Sequence[str]) -> np.ndarray:
        """(nbody,) index into `links` colouring each body (-1: none, e.g. mallet).

        A body takes the colour of its nearest ancestor (or itself) in
        `links`, so fixed children such as a backpack follow the chest."""
        m, pos = self._m, {name: i for i, name in enumerate(links)}
        out = np.full(m.nbody, -1)
        for b in range(1, m.nbody):
            a = b
            while a > 0 and self.body_names[a] not in pos:
                a = int(m.body_parentid[a])
            if a > 0 and b not in self._mallets:
                out[b] = pos[self.body_names[a]]
        return out

    def set_qpos(self, qpos: np.ndarray) -> None:
        """Recompute body poses from `qpos` (model.nq,) and push them (world frame)."""
        qpos = np.asarray(qpos, float)
        if qpos.shape != (self._m.nq,):  # a source without model state (e.g. a bare replay)
            return
        with self._lock:
            self._d.qpos[:] = qpos
            mujoco.mj_kinematics(self._m, self._d)
            xpos, xquat = self._d.xpos.copy(), self._d.xquat.copy()
        # One vectorised comparison instead of viser's per-setter np.allclose:
        # only bodies that moved are touched (fixed and parked ones never are).
        moved = (np.abs(xpos - self._sent_pos).max(axis=1) > 1e-5) | (
            np.abs(xquat - self._sent_quat).max(axis=1) > 1e-5
        )
        moved[0] = False
        for b in np.flatnonzero(moved).tolist():
            f = self._frames[b]
            if f is None:  # only the world body (0, never moved) has no frame
                continue
            f.position = xpos[b]
            f.wxyz = xquat[b]
            if b in self._park:
                shown = bool(np.linalg.norm(xpos[b] - self._park[b]) > 0.3)
                if shown != self._mallet_shown[b]:
                    self._mallet_shown[b] = shown
                    f.visible = shown
        self._sent_pos[moved] = xpos[moved]
        self._sent_quat[moved] = xquat[moved]

    def set_codes(self, codes: np.ndarray) -> None:
        """Recolour bodies whose state code (into colors.STATES) changed."""
        changed = np.flatnonzero(codes != self._codes)
        for b in changed:
            if b == 0 or b in self._mallets or codes[b] < 0:
                continue
            rgb = color_of(int(codes[b]))
            for h in self._geoms[b]:
                h.color = rgb
        self._codes = codes.copy()

    def state_of(self, body: str) -> str:
        """Current colour state of a body ("normal", "collision", ...)."""
        code = int(self._codes[self.body_names.index(body)])
        return STATES[code] if code >= 0 else "normal"

    def pick(self, origin: Sequence[float], direction: Sequence[float], fallback: str) -> Pick:
        """Cast the click ray into the robot (mallets and floor excluded) at the
        drawn pose; `fallback` is the clicked body if the ray misses (pose lag)."""
        d = np.asarray(direction, float)
        d = d / (np.linalg.norm(d) or 1.0)
        geom = np.full(1, -1, dtype=np.int32)
        with self._lock:
            dist = mujoco.mj_ray(
                self._m, self._d, np.asarray(origin, float), d, self._ray_groups, 0, -1, geom
            )
        dirn = (float(d[0]), float(d[1]), float(d[2]))
        if dist < 0 or geom[0] < 0 or int(self._m.geom_bodyid[geom[0]]) in self._mallets:
            return Pick(fallback, None, dirn)
        p = np.asarray(origin, float) + dist * d
        body = self.body_names[int(self._m.geom_bodyid[geom[0]])]
        return Pick(body, (float(p[0]), float(p[1]), float(p[2])), dirn)
