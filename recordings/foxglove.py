"""Foxglove 3D topics: per-link poses (`foxglove.FrameTransforms`) and link geometry coloured by
the detector's state (`foxglove.SceneUpdate`), protobuf-encoded with Foxglove's own schemas.

Why protobuf: the schemas come from Foxglove's published `foxglove-schemas-protobuf`
package, so the file carries exactly the definitions Foxglove ships (nothing
re-typed that could drift), and the messages are compact binary.

Every body of the MuJoCo model that has geometry is one frame (`world` → body,
its world pose) and one scene entity locked to that frame: boxes, cylinders
(capsules drawn as cylinders of the same length), spheres; the floor plane is
left to Foxglove's grid. A body takes the state of the nearest monitored joint
at or above it in the kinematic tree.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.descriptor_pb2 import FileDescriptorSet

__all__ = ["STATE_COLOURS", "RobotScene", "descriptor_set"]

#: RGBA per link state code: 0 the model's own colour, then collision, planned, fault.
STATE_COLOURS: dict[int, tuple[float, float, float, float] | None] = {
    0: None,
    1: (0.90, 0.10, 0.10, 1.0),  # flagged (unplanned): red
    2: (0.20, 0.45, 0.95, 1.0),  # flagged inside declared planned contact: blue
    3: (0.70, 0.20, 0.80, 1.0),  # non-finite input (fault): purple
}

_BOX, _SPHERE, _CAPSULE, _CYLINDER = 6, 2, 3, 5  # mujoco.mjtGeom values


def descriptor_set(message_class: Any) -> bytes:
    """The serialized `FileDescriptorSet` of a protobuf message with all its dependencies,
    the schema data MCAP's `protobuf` encoding expects."""
    fds = FileDescriptorSet()
    seen: set[str] = set()

    def add(fd: Any) -> None:
        for dep in fd.dependencies:
            if dep.name not in seen:
                seen.add(dep.name)
                add(dep)
        fd.CopyToProto(fds.file.add())

    add(message_class.DESCRIPTOR.file)
    return fds.SerializeToString()


@dataclass(frozen=True)
class _Geom:
    kind: int
    pos: np.ndarray  # (3,) in the body frame, m
    quat: np.ndarray  # (4,) w x y z
    size: np.ndarray  # (3,) MuJoCo geom size
    rgba: np.ndarray  # (4,)


class RobotScene:
    """Builds /tf and /scene messages for `model` (a `mujoco.MjModel`).

    `joint_links` are the links (body names) of the monitored joints in column
    order. Owns a private `MjData`: use one instance from one thread only.
    """

    def __init__(self, model: Any, joint_links: Sequence[str]) -> None:
        import mujoco

        self._mj = mujoco
        self.model = model
        self._data = mujoco.MjData(model)
        names = [
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or "" for b in range(model.nbody)
        ]
        column = {link: i for i, link in enumerate(joint_links)}
        bodies, geoms, cols = [], [], []
        for b in range(1, model.nbody):
            g = [
                _Geom(
                    int(model.geom_type[i]),
                    model.geom_pos[i].copy(),
                    model.geom_quat[i].copy(),
                    model.geom_size[i].copy(),
                    model.geom_rgba[i].copy(),
                )
                for i in range(model.ngeom)
                if model.geom_bodyid[i] == b
                and int(model.geom_type[i]) in (_BOX, _SPHERE, _CAPSULE, _CYLINDER)
            ]
            if not g:
                continue
            up = b
            while up and names[up] not in column:
                up = int(model.body_parentid[up])
            bodies.append(b)
            geoms.append(g)
            cols.append(column.get(names[up], -1) if up else -1)
        self.body_ids = np.array(bodies, dtype=int)
        self.frames = tuple(names[b] for b in bodies)
        self._geoms = geoms
        self.column = np.array(cols, dtype=int)  # (n_frames,) joint column, -1 none

    def body_codes(self, joint_codes: np.ndarray) -> np.ndarray:
        """`(n_frames,)` state codes from `(n_joints,)` ones (0 where no monitored joint)."""
        codes = np.asarray(joint_codes)
        return np.where(self.column >= 0, codes[np.maximum(self.column, 0)], 0)

    def transforms(self, qpos: np.ndarray, t_ns: int) -> bytes:
        """`foxglove.FrameTransforms`: every frame's world pose at generalised positions `qpos`."""
        d = self._data
        d.qpos[:] = qpos
        self._mj.mj_kinematics(self.model, d)
        pos = d.xpos[self.body_ids]
        quat = d.xquat[self.body_ids]
        msg = FrameTransforms()
        sec, nsec = divmod(int(t_ns), 1_000_000_000)
        for name, p, q in zip(self.frames, pos.tolist(), quat.tolist()):
            tf = msg.transforms.add()
            tf.timestamp.seconds, tf.timestamp.nanos = sec, nsec
            tf.parent_frame_id = "world"
            tf.child_frame_id = name
            tf.translation.x, tf.translation.y, tf.translation.z = p
            tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z = q
        return msg.SerializeToString()

    def scene(self, codes: np.ndarray, t_ns: int) -> bytes:
        """`foxglove.SceneUpdate`: one entity per frame, locked to it, coloured by `codes`
        (`(n_frames,)` keys of `STATE_COLOURS`)."""
        msg = SceneUpdate()
        sec, nsec = divmod(int(t_ns), 1_000_000_000)
        for name, geoms, code in zip(self.frames, self._geoms, np.asarray(codes).tolist()):
            e = msg.entities.add()
            e.timestamp.seconds, e.timestamp.nanos = sec, nsec
            e.frame_id = name
            e.id = name
            e.frame_locked = True
            colour = STATE_COLOURS.get(int(code))
            for g in geoms:
                if g.kind == _BOX:
                    prim = e.cubes.add()
                    size = 2.0 * g.size
                elif g.kind == _SPHERE:
                    prim = e.spheres.add()
                    size = np.full(3, 2.0 * g.size[0])
                else:  # cylinder; a capsule as a cylinder over its whole length
                    prim = e.cylinders.add()
                    length = 2.0 * g.size[1] + (2.0 * g.size[0] if g.kind == _CAPSULE else 0.0)
                    size = np.array([2.0 * g.size[0], 2.0 * g.size[0], length])
                    prim.bottom_scale = prim.top_scale = 1.0
                prim.pose.position.x, prim.pose.position.y, prim.pose.position.z = g.pos.tolist()
                o = prim.pose.orientation
                o.w, o.x, o.y, o.z = g.quat.tolist()
                prim.size.x, prim.size.y, prim.size.z = size.tolist()
                c = colour or tuple(g.rgba.tolist())
                prim.color.r, prim.color.g, prim.color.b, prim.color.a = c
        return msg.SerializeToString()
