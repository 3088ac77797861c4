"""Settings of the 3D view."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ViewerConfig:
    """How the viser view is served and refreshed.

    `token`: when set, a browser client may only hit, teleoperate or change
    settings after entering it in the panel (per client). `pose_hz` is the
    rate robot poses are pushed (30-60; viser batches at 1/60 s anyway).
    """

    host: str = "127.0.0.1"
    port: int = 8080
    token: str | None = None
    pose_hz: float = 30.0
    panel_hz: float = 3.0  # joint table, event log, banner, health
    plot_hz: float = 5.0  # uplot refresh (each update resends the arrays)
    plot_points: int = 300  # points per plotted series (decimated from the history)
    plot_history: int = 8000  # frames kept for the plots (64 s at 125 Hz)
    collision_hold: float = 3.0  # s (wall clock) a collided link stays marked
    impact_hold: float = 1.5  # s (wall clock) an impact marker stays after contact
    label: str = "jointguard"
    allow_hosts: tuple[str, ...] = ()  # page origins accepted besides loopback and `host`

    def __post_init__(self) -> None:
        if not 1.0 <= self.pose_hz <= 120.0:
            raise ValueError(f"pose_hz must be within 1..120, got {self.pose_hz}")
        if self.panel_hz <= 0 or self.plot_hz <= 0:
            raise ValueError("panel_hz and plot_hz must be > 0")
        if self.plot_points < 10:
            raise ValueError(f"plot_points must be >= 10, got {self.plot_points}")
        if not 100 <= self.plot_history <= 100_000:
            raise ValueError(f"plot_history must be within 100..100000, got {self.plot_history}")
        if self.impact_hold < 0:
            raise ValueError(f"impact_hold must be >= 0, got {self.impact_hold}")
        if self.collision_hold < 0:
            raise ValueError(f"collision_hold must be >= 0, got {self.collision_hold}")
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be within 0..65535, got {self.port}")
        if self.token is not None and not self.token:
            raise ValueError("token must be a non-empty string or None")
