"""Obstacles in the viser scene, shared by every viewer: one shape per obstacle, coloured
by the body region it stands in for, and a red marker on every contact whose peak force
exceeds that region's limit.

Drawn from `ViewFrame.obstacles` / `ViewFrame.contacts` (the GET /api/obstacles and
GET /api/contacts objects); the pool's MuJoCo geoms are invisible in the model, so
`web.scene` never draws them. Shapes follow `sim.obstacles.ObstacleSpec.size`: FULL
dimensions in m (box edges x, y, z; sphere (diameter,); capsule (diameter, length) along
the local z axis, end to end).
"""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh
import viser

from sim.obstacles import REGION_NAMES

__all__ = ["EXCEEDED_COLOR", "ObstacleScene", "obstacle_mesh", "region_color", "region_hex"]

# One colour per region, in `sim.obstacles.REGION_NAMES` order. None of them is a link
# state's colour (red, orange, pink, purple, teal: web.colors) or the mallet's brown.
_REGION_PALETTE: tuple[tuple[int, int, int], ...] = (
    (40, 110, 200),  # blue
    (50, 160, 60),  # green
    (100, 80, 190),  # indigo
    (190, 160, 110),  # tan
    (150, 150, 20),  # olive
    (80, 100, 120),  # slate
)
EXCEEDED_COLOR = (220, 0, 0)  # a contact over its region's limit
OPACITY = 0.8  # the link behind an obstacle stays visible
MAX_MARKERS = 20  # exceeded-contact markers kept in the scene at once


def region_color(region: str) -> tuple[int, int, int]:
    """The colour obstacles of `region` are drawn in (grey for an unknown region)."""
    if region not in REGION_NAMES:
        return (150, 150, 150)
    return _REGION_PALETTE[REGION_NAMES.index(region) % len(_REGION_PALETTE)]


def region_hex(region: str) -> str:
    r, g, b = region_color(region)
    return f"#{r:02x}{g:02x}{b:02x}"


def obstacle_mesh(shape: str, size: Sequence[float]) -> trimesh.Trimesh:
    """A mesh of the obstacle in its own frame (centred; a capsule along z), `size` as in
    `ObstacleSpec.size` (full dimensions, m). ValueError for an unknown shape."""
    s = [float(x) for x in size]
    if shape == "box":
        return trimesh.creation.box(extents=s[:3])
    if shape == "sphere":
        return trimesh.creation.icosphere(subdivisions=2, radius=s[0] / 2)
    if shape == "capsule":
        r = s[0] / 2
        return trimesh.creation.capsule(height=max(s[1] - 2 * r, 0.0), radius=r, count=[16, 16])
    raise ValueError(f"shape: unknown obstacle shape {shape!r}")


def pose_of(ob: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) m and quaternion (4,) wxyz of an obstacle dict, world frame, now."""
    p = np.asarray(ob.get("position") or (0.0, 0.0, 0.0), float)
    q = np.asarray(ob.get("quat") or (1.0, 0.0, 0.0, 0.0), float)
    return p, q


def obstacle_title(ob: Mapping[str, Any]) -> str:
    """ "#1 box · hand · fixed": how the view names an obstacle (menu, label, tables)."""
    return f"#{ob.get('id')} {ob.get('shape')} · {ob.get('region')} · {ob.get('mount')}"


@dataclass
class _Drawn:
    key: tuple  # (shape, size, region, mount): a change redraws the shape
    frame: viser.FrameHandle
    shape: viser.MeshHandle
    pin: viser.LineSegmentsHandle | None
    label: viser.LabelHandle
    pos: np.ndarray
    quat: np.ndarray
    text: str


class ObstacleScene:
    """The obstacles and exceeded-contact markers under `/obstacles` and `/contacts`.

    `sync` adds, moves and removes shapes to match the newest obstacle list; `show_contacts`
    marks contacts over their limit. Both only touch nodes that changed; thread-safe.
    """

    def __init__(self, server: viser.ViserServer) -> None:
        self._scene = server.scene
        self._lock = threading.Lock()
        self._drawn: dict[int, _Drawn] = {}
        # contact_id → (wall time its contact ended or None while on, marker handles)
        self._markers: dict[Any, tuple[float | None, list[viser.SceneNodeHandle]]] = {}

    @property
    def ids(self) -> list[int]:
        with self._lock:
            return list(self._drawn)

    def sync(self, obstacles: Sequence[Mapping[str, Any]]) -> None:
        """Draw exactly `obstacles` (obstacle dicts, pose now)."""
        with self._lock:
            seen: set[int] = set()
            for ob in obstacles:
                oid = int(ob["id"])
                seen.add(oid)
                size = tuple(ob.get("size") or ())
                key = (ob.get("shape"), size, ob.get("region"), ob.get("mount"))
                d = self._drawn.get(oid)
                if d is not None and d.key != key:
                    _drop(d)
                    d = None
                if d is None:
                    self._drawn[oid] = self._add(oid, ob, key)
                else:
                    self._move(d, ob)
            for oid in [i for i in self._drawn if i not in seen]:
                _drop(self._drawn.pop(oid))

    def _add(self, oid: int, ob: Mapping[str, Any], key: tuple) -> _Drawn:
        sc = self._scene
        p, q = pose_of(ob)
        frame = sc.add_frame(f"/obstacles/{oid}", show_axes=False, position=p, wxyz=q)
        mesh = obstacle_mesh(str(ob.get("shape")), ob.get("size") or (0.1,))
        shape = sc.add_mesh_simple(
            f"/obstacles/{oid}/shape",
            np.asarray(mesh.vertices, np.float32),
            np.asarray(mesh.faces, np.uint32),
            color=region_color(str(ob.get("region"))),
            opacity=OPACITY,
            flat_shading=ob.get("shape") == "box",
            cast_shadow=False,
            receive_shadow=False,
        )
        pin = self._pin(oid, p) if ob.get("mount") == "fixed" else None
        text = _label_text(ob)
        top = float(np.max(np.abs(mesh.vertices))) + 0.03
        label = sc.add_label(
            f"/obstacles/{oid}/label",
            text,
            position=(0.0, 0.0, top),
            font_screen_scale=0.7,
            anchor="bottom-center",
        )
        return _Drawn(key, frame, shape, pin, label, p, q, text)

    def _pin(self, oid: int, p: np.ndarray) -> viser.LineSegmentsHandle:
        """A dark line from a fixed obstacle down to the floor: it is anchored there.
        World frame (`/obstacle_pins`, not under the obstacle's frame, which may turn)."""
        return self._scene.add_line_segments(
            f"/obstacle_pins/{oid}",
            points=np.array([[p, (p[0], p[1], 0.0)]], np.float32),
            colors=np.array((60, 60, 60), np.uint8),
            thickness=0.006,
        )

    def _move(self, d: _Drawn, ob: Mapping[str, Any]) -> None:
        p, q = pose_of(ob)
        if np.abs(p - d.pos).max() > 1e-5 or np.abs(q - d.quat).max() > 1e-5:
            d.frame.position, d.frame.wxyz = p, q
            d.pos, d.quat = p, q
            if d.pin is not None:
                d.pin.points = np.array([[p, (p[0], p[1], 0.0)]], np.float32)
        text = _label_text(ob)
        if text != d.text:
            d.label.text, d.text = text, text

    def remove_all(self) -> None:
        with self._lock:
            for d in self._drawn.values():
                _drop(d)
            self._drawn.clear()

    def show_contacts(
        self,
        contacts: Sequence[Mapping[str, Any]],
        obstacles: Sequence[Mapping[str, Any]],
        now: float,
        hold: float,
    ) -> None:
        """A red sphere and label ("212 N > 140 N") on each contact over its limit, at its
        `point` (world, m) if the contact has one, else on its obstacle; kept while the
        contact lasts and `hold` s of wall time `now` after it ended."""
        by_id = {int(o["id"]): o for o in obstacles if "id" in o}
        recent = list(contacts)[-MAX_MARKERS:]
        still_open = {c.get("contact_id") for c in recent if c.get("t_end") is None}
        with self._lock:
            # A marker drawn while its contact lasted whose contact is no longer among the
            # recent ones (more than MAX_MARKERS since) never sees its end: it ends now.
            for cid, (t0, handles) in list(self._markers.items()):
                if t0 is None and handles and cid not in still_open:
                    self._markers[cid] = (now, handles)
            for c in recent:
                if c.get("verdict") != "exceeded":
                    continue
                cid = c.get("contact_id")
                ended = c.get("t_end") is not None
                if cid in self._markers:
                    t0, handles = self._markers[cid]
                    if ended and t0 is None and handles:
                        self._markers[cid] = (now, handles)
                    continue
                where = _marker_at(c, by_id.get(int(c.get("obstacle_id", -1))))
                if where is None:
                    continue
                self._markers[cid] = (now if ended else None, self._marker(cid, c, *where))
            for cid, (t0, handles) in list(self._markers.items()):
                if t0 is not None and now - t0 > hold and handles:
                    for h in handles:
                        h.remove()
                    self._markers[cid] = (t0, [])  # remembered: never drawn twice
            if len(self._markers) > 200:
                for cid in [k for k, v in self._markers.items() if not v[1]][:100]:
                    del self._markers[cid]

    def _marker(
        self, cid: Any, c: Mapping[str, Any], where: np.ndarray, around: float | None
    ) -> list[viser.SceneNodeHandle]:
        """A solid red ball at the contact point, or (`around`: the obstacle's bounding
        radius, m) a red wire cage around the obstacle when the contact has no point."""
        force, limit = float(c.get("peak_force") or 0.0), float(c.get("limit") or 0.0)
        ratio = force / limit if limit > 0 else 1.0
        radius = float(np.clip(0.02 * np.sqrt(ratio), 0.02, 0.06))
        if around is not None:
            radius = around + 0.02
        ball = self._scene.add_icosphere(
            f"/contacts/{cid}/point",
            radius=radius,
            color=EXCEEDED_COLOR,
            position=tuple(where),
            wireframe=around is not None,
            subdivisions=2,
            cast_shadow=False,
            receive_shadow=False,
        )
        label = self._scene.add_label(
            f"/contacts/{cid}/label",
            f"OVER LIMIT {force:.0f} N > {limit:.0f} N · {c.get('link')}",
            position=tuple(where + np.array([0.0, 0.0, radius + 0.02])),
            font_screen_scale=0.8,
            anchor="bottom-center",
        )
        return [ball, label]

    def marked(self) -> list[Any]:
        """contact_ids whose over-limit marker is in the scene now."""
        with self._lock:
            return [cid for cid, (_, handles) in self._markers.items() if handles]


def _drop(d: _Drawn) -> None:
    d.frame.remove()  # and the shape and label beneath it
    if d.pin is not None:
        d.pin.remove()


def _label_text(ob: Mapping[str, Any]) -> str:
    tail = " · IN CONTACT" if ob.get("in_contact") else ""
    return obstacle_title(ob) + tail


def _marker_at(
    c: Mapping[str, Any], ob: Mapping[str, Any] | None
) -> tuple[np.ndarray, float | None] | None:
    """Where a contact's marker goes: its `point` (if the contact dict has one), else around
    its obstacle (centre, bounding radius m); None if neither is known."""
    point = c.get("point")
    if point is not None and len(point) == 3 and np.all(np.isfinite(point)):
        return np.asarray(point, float), None
    if ob is None:
        return None
    return pose_of(ob)[0], bounding_radius(ob)


def bounding_radius(ob: Mapping[str, Any]) -> float:
    """Radius (m) of the sphere around an obstacle's centre that holds its shape
    (`sim.obstacles.ObstacleSpec.bounding_radius`, from an obstacle dict)."""
    size = [float(s) for s in ob.get("size") or (0.1,)]
    if ob.get("shape") == "box":
        return 0.5 * float(np.linalg.norm(size))
    return 0.5 * max(size)
