"""SimConfig: every setting of the simulated humanoid, validated on construction."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

MotionName = Literal["idle", "head_sweep", "wave", "squat", "twist"]
MOTIONS: tuple[str, ...] = ("idle", "head_sweep", "wave", "squat", "twist")


@dataclass(frozen=True)
class SimConfig:
    """Settings of :class:`sim.Simulator`.

    Time in s, lengths in m. Sensor noise is expressed in units of each servo class's
    reading quantum (LSB), so one number fits the 20 W and the 200 W servos.

    - ``seed``: seed of the one numpy Generator every noise draw comes from.
    - ``control_dt``: the control cycle (THORMANG3: 8 ms); desired positions change once per
      cycle and are held in between. Must be a whole multiple of ``timestep``.
    - ``timestep``: the physics step.
    - ``mounted``: pelvis held fixed at standing height (feet just clear of the floor);
      False gives a free joint standing on the floor.
    - ``position_noise``: encoder jitter before quantisation, std in encoder counts.
    - ``velocity_noise``: std of the velocity reading in velocity LSB.
    - ``torque_noise``: std of the current sensor in current LSB.
    - ``glitch_rate``: probability per joint per sample of a single-sample torque outlier.
    - ``glitch_scale``: outlier size as a fraction of the servo's torque limit (uniform in
      [0.2, 1] times this, random sign).
    - ``motion``: the motion running at start.
    - ``n_mallets``: mallet heads in the model ("mallet", "mallet_1", ...): how many mallet
      hits can be in the air at once.
    - ``pulse_duration``: default duration of a force pulse (``hit(mode="pulse")``).
    """

    seed: int | None = 0
    control_dt: float = 0.008
    timestep: float = 0.001
    mounted: bool = True
    position_noise: float = 0.3
    velocity_noise: float = 2.0
    torque_noise: float = 1.0
    glitch_rate: float = 0.002
    glitch_scale: float = 0.3
    motion: MotionName = "idle"
    n_mallets: int = 3
    pulse_duration: float = 0.01

    def __post_init__(self) -> None:
        for name in ("control_dt", "timestep", "pulse_duration"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"SimConfig.{name} must be a positive number, got {v!r}")
        ratio = self.control_dt / self.timestep
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ValueError(
                f"SimConfig.control_dt ({self.control_dt}) must be a whole multiple of "
                f"SimConfig.timestep ({self.timestep})"
            )
        for name in ("position_noise", "velocity_noise", "torque_noise", "glitch_scale"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"SimConfig.{name} must be a number >= 0, got {v!r}")
        if not (isinstance(self.glitch_rate, int | float) and 0 <= self.glitch_rate <= 1):
            raise ValueError(f"SimConfig.glitch_rate must be in [0, 1], got {self.glitch_rate!r}")
        if self.motion not in MOTIONS:
            raise ValueError(f"SimConfig.motion must be one of {MOTIONS}, got {self.motion!r}")
        if not (isinstance(self.n_mallets, int) and 1 <= self.n_mallets <= 8):
            raise ValueError(f"SimConfig.n_mallets must be an int in 1..8, got {self.n_mallets!r}")
        if self.seed is not None and not isinstance(self.seed, int):
            raise ValueError(f"SimConfig.seed must be an int or None, got {self.seed!r}")

    @property
    def substeps(self) -> int:
        """Physics steps per control cycle."""
        return round(self.control_dt / self.timestep)

    def replace(self, **changes) -> SimConfig:
        """A validated copy with ``changes`` applied."""
        return dataclasses.replace(self, **changes)
