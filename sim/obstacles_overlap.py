"""Whether an obstacle about to be placed (or moved) would overlap the robot.

An obstacle put inside a link is pushed out by the contact solver at once: forces of
meganewtons, links thrown past their joint limits, for good (a 0.5 m sphere placed over
the torso left the right arm 0.4 rad beyond its limits and an event open). So a pose that
overlaps a link by more than `MAX_OVERLAP` is refused, naming the link.
"""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = ["MAX_OVERLAP", "ObstacleOverlapError", "deepest_overlap"]

#: m a placed or moved obstacle may overlap a link (touching, or a slight press, is fine).
MAX_OVERLAP = 0.005


class ObstacleOverlapError(ValueError):
    """The obstacle's pose overlaps a robot link (the message names it)."""


def deepest_overlap(
    m: mujoco.MjModel, d: mujoco.MjData, geom: int, robot_geoms: np.ndarray
) -> tuple[int, float]:
    """The robot geom `geom` overlaps most and by how much (m, > 0), or (-1, 0.0) for
    none; poses as `d` has them (after `mj_kinematics`)."""
    near = robot_geoms[
        np.linalg.norm(d.geom_xpos[robot_geoms] - d.geom_xpos[geom], axis=1)
        < m.geom_rbound[robot_geoms] + m.geom_rbound[geom]
    ]
    worst, depth = -1, 0.0
    for o in near:
        dist = mujoco.mj_geomDistance(m, d, geom, int(o), 0.0, None)
        if -dist > depth:
            worst, depth = int(o), -dist
    return worst, depth
