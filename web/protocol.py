"""What the 3D view needs from a monitoring session.

`web` sits below `app` and must not import it: the session (in `app`)
implements `MonitorBackend`, and the viewer only ever talks to it through
these calls. Every command may raise `ValueError` with a message that names
the problem; the viewer shows it to the operator and carries on.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from contextvars import ContextVar
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

__all__ = ["JointMeta", "MonitorBackend", "ViewFrame"]


#: The 3D view's client whose operator action is running (set by `panels.common.Guard`
#: around it): the session logs the action's sender as `view:CLIENT`.
ACTING_CLIENT: ContextVar[int | None] = ContextVar("jointguard_acting_client", default=None)


@dataclass(frozen=True)
class JointMeta:
    """One monitored joint, in detector column order."""

    id: int
    name: str
    link: str  # MuJoCo body (= URDF child link) this joint moves
    servo: str  # servo class, e.g. "20W", "100W", "200W"


@dataclass(frozen=True)
class ViewFrame:
    """The latest control cycle, as the view draws it.

    Per-joint arrays have shape `(n,)` or `(n, 3)` in `MonitorBackend.joints`
    order. Angles in rad, velocities in rad/s, torques in N·m, times in s of
    the session clock.
    """

    t: float
    cycle: int
    ready: bool
    qpos: np.ndarray  # (model.nq,) MuJoCo generalised positions, for drawing
    q: np.ndarray  # (n,) measured position
    qd: np.ndarray  # (n,) measured velocity
    tau: np.ndarray  # (n,) measured torque
    q_des: np.ndarray  # (n,) desired position
    tau_filtered: np.ndarray  # (n,) Hampel-filtered torque (last sample of the window)
    values: np.ndarray  # (n, 3) v1 position change, v2 tracking error, v3 torque slope
    thresholds: np.ndarray  # (n, 3) MAM, dP_max, S_max (effective)
    conditions: np.ndarray  # (n, 3) bool
    collision: np.ndarray  # (n,) bool, final fused flag
    fault: np.ndarray  # (n,) bool, non-finite input this cycle
    planned: np.ndarray  # (n,) bool, inside a declared expected contact now
    ranges: np.ndarray  # (n, 3) max-min over the window of position, velocity, filtered torque
    excess_torque: np.ndarray  # (n,)
    stop_latched: bool = False
    held: frozenset[str] = frozenset()  # joint names the reaction is holding
    policy: str = "hold"
    source: str = "sim"
    events: Sequence[Mapping[str, Any]] = ()  # GET /api/events objects, newest last
    hits: Sequence[Mapping[str, Any]] = ()  # GET /api/hits objects, newest last
    health: Mapping[str, Any] = field(default_factory=dict)  # GET /api/health object
    config: Mapping[str, Any] = field(default_factory=dict)  # GET /api/config object
    # Optional (added for the view): motion presets `set_motion` accepts, and
    # the one running now. Empty/None: the view offers idle/head_sweep/wave.
    motions: Sequence[str] = ()
    motion: str | None = None
    # (n,) bool: joints whose conditions stayed violated long enough to colour their links
    # (`web.colors.Attention`); None: any condition violated this cycle.
    attention: np.ndarray | None = None
    # What the reaction holds and why (`app.reaction.Reaction.status()`): `latched`,
    # `stop` ({t, joints: names} or None), `held` (names), `chains` (held chain →
    # {since, flagged}), `last_cleared`. Empty: the view knows only `held`/`stop_latched`.
    reaction: Mapping[str, Any] = field(default_factory=dict)
    # A replay: the flags the recording's own detector raised this cycle, (n,) bool, shown
    # beside the new ones (None: live, or a recording without flags); `t_recording` s of the
    # recording's clock.
    recorded_collision: np.ndarray | None = None
    t_recording: float | None = None
    # Obstacles in the scene (issue 13): `GET /api/obstacles` objects (id, shape, size,
    # mount, region, position/quat NOW (world, m, wxyz), placed_position/placed_quat,
    # stiffness, limits, in_contact), and `GET /api/contacts` objects (ground truth of each
    # robot-obstacle contact: link, peak_force, verdict, ...), oldest first.
    obstacles: Sequence[Mapping[str, Any]] = ()
    contacts: Sequence[Mapping[str, Any]] = ()
    # The momentum residual (N·m, (n,)) and this cycle's limit on |residual| (N·m, (n,)):
    # zeros in mode "conditions"; None: a backend without them.
    residual: np.ndarray | None = None
    residual_limit: np.ndarray | None = None


class MonitorBackend(Protocol):
    """The session as the viewer sees it. Calls are thread-safe; commands are
    queued and applied by the session loop at the next cycle boundary."""

    @property
    def joints(self) -> Sequence[JointMeta]: ...

    @property
    def model(self) -> Any:
        """The `mujoco.MjModel` of the robot (body names are link names)."""

    def latest(self) -> ViewFrame | None:
        """The newest cycle, or None before the first one."""

    def hit(
        self,
        link: str,
        *,
        intensity: str | None = "medium",
        point: Sequence[float] | None = None,
        direction: Sequence[float] | None = None,
    ) -> int:
        """Launch the virtual mallet at `link` (world-frame point and direction, m)."""

    def set_config(self, changes: Mapping[str, Any]) -> Mapping[str, Any]:
        """Partial detector/reaction settings (the PUT /api/config body)."""

    def set_motion(self, name: str) -> None: ...

    def set_targets(self, targets: Mapping[str, float]) -> None:
        """Teleoperation: joint name → target position, rad."""

    def declare_planned(self, joint_ids: Sequence[int], duration: float) -> None: ...

    def clear_stop(self) -> None: ...

    # A replay's transport. Optional: a backend without them (or a live source) has no
    # timeline; `replay_status` raises ValueError when the source is not a replay.
    # Recording (optional: a backend without them shows no recording controls).
    def recording_status(self) -> Mapping[str, Any]:
        """`GET /api/recording`: active, file, duration (s), bytes, dropped, complete."""

    def start_recording(self) -> Mapping[str, Any]:
        """Start a new recording; ValueError when one is running."""

    def stop_recording(self) -> Mapping[str, Any]:
        """Stop the recording and finish its file; ValueError when none is running."""

    # Obstacles (optional: a backend without them shows no obstacle tools). `spec` is a
    # `sim.obstacles.ObstacleSpec`, `pose` a `sim.obstacles.ObstaclePose`; ValueError names
    # the field (the pool full, an unknown id, a bad size...).
    def add_obstacle(self, spec: Any, *, sender: str = "view") -> Mapping[str, Any]:
        """Place an obstacle; its `GET /api/obstacles` object (with its `id`)."""

    def move_obstacle(
        self, obstacle_id: int, pose: Any, *, sender: str = "view"
    ) -> Mapping[str, Any]:
        """Re-pose obstacle `obstacle_id`; its object."""

    def remove_obstacle(self, obstacle_id: int, *, sender: str = "view") -> Mapping[str, Any]:
        """Take obstacle `obstacle_id` out of the scene."""

    def obstacles(self) -> Sequence[Mapping[str, Any]]:
        """The obstacles in the scene now (the same objects as `ViewFrame.obstacles`)."""

    def replay_status(self) -> Mapping[str, Any]:
        """`GET /api/replay`: position, start, end, duration, speed, playing, loop, file,
        hits (markers: hit_id, link, t)."""

    def replay_control(
        self,
        action: str,
        *,
        t: float | None = None,
        speed: float | str | None = None,
        loop: bool | None = None,
    ) -> Mapping[str, Any]:
        """`action` "play", "pause", "step", "seek" (to `t`, s) or "set" (speed/loop only)."""
