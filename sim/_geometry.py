"""Small rotation helpers (URDF rpy, quaternions in MuJoCo's w-x-y-z order)."""

from __future__ import annotations

import numpy as np


def rpy_to_mat(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes x, y, z) -> (3, 3) rotation ``Rz @ Ry @ Rx``."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def mat_to_quat(m: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> unit quaternion (4,) w, x, y, z."""
    t = np.trace(m)
    if t > 0:
        s = np.sqrt(t + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    quat = np.asarray(q, dtype=float)
    return quat / np.linalg.norm(quat)


def axis_angle_mat(axis, angle: float) -> np.ndarray:
    """Rotation by ``angle`` (rad) about unit ``axis`` (3,)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def frame_from_z(z) -> np.ndarray:
    """A rotation whose z axis is ``z`` (3,) and whose x axis is as close to world up as
    possible (world x when ``z`` is vertical)."""
    z = np.asarray(z, dtype=float)
    z = z / np.linalg.norm(z)
    ref = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = ref - z * (ref @ z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def box_inertia(boxes, mass: float, com) -> np.ndarray:
    """(3, 3) inertia about ``com`` of ``mass`` spread uniformly over the union of ``boxes``
    (each ``size`` full edges, ``xyz``, ``rpy`` in the link frame); overlaps count twice."""
    vols = np.array([np.prod(b.size) for b in boxes])
    com = np.asarray(com, dtype=float)
    inertia = np.zeros((3, 3))
    for b, v in zip(boxes, vols):
        mi = mass * v / vols.sum()
        sx, sy, sz = b.size
        local = mi / 12.0 * np.diag([sy**2 + sz**2, sx**2 + sz**2, sx**2 + sy**2])
        rot = rpy_to_mat(b.rpy)
        r = np.asarray(b.xyz) - com
        inertia += rot @ local @ rot.T + mi * (r @ r * np.eye(3) - np.outer(r, r))
    return inertia
