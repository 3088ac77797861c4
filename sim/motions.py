"""Trajectory generators for the desired positions, and the smoother that follows them.

A motion maps time since it started (s) to a goal pose (n,) rad in :data:`sim.robot.JOINTS`
order; each is the default pose plus smooth per-joint offsets, faded in over its first second:

- ``idle``: hold :data:`sim.robot.DEFAULT_POSE`.
- ``head_sweep``: neck yaw (28) sweeps ±0.8 rad, period 4 s (paper, Figure 2).
- ``wave``: right arm raised, forearm up, elbow yaw (7) waves ±0.4 rad, period 2 s.
- ``squat``: both legs fold (hip/knee/ankle pitch 0.6/1.2/0.6 rad) with the arms reaching
  forward, period 4 s (whole body; the pelvis stays mounted).
- ``twist``: torso yaw (27) ±0.4 rad with counter-swinging arms and head, period 4 s.

The :class:`Smoother` turns any goal sequence (motions, operator targets, a switch between
them) into desired positions within each joint's velocity and acceleration limits.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from . import _kernel
from .robot import DEFAULT_POSE, JOINT_NAMES, JOINTS

N = len(JOINTS)
_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}
LOWER = np.array([j.lower for j in JOINTS])
UPPER = np.array([j.upper for j in JOINTS])
# Commanded speeds stay at half the servos' no-load speed (about 1.6-1.7 rad/s).
VMAX = np.array([0.5 * j.servo_class.speed for j in JOINTS])
AMAX = np.full(N, 6.0)  # rad/s²


def pose_array(pose: dict[str, float]) -> np.ndarray:
    out = np.zeros(N)
    for name, v in pose.items():
        out[_INDEX[name]] = v
    return out


DEFAULT = pose_array(DEFAULT_POSE)
# np.clip's Python wrapper costs more than its arithmetic on (29,) arrays; the ufunc behind it
# is min(max(x, lo), hi), the same values as np.minimum(np.maximum(...)) for every bound
# here (none is NaN or a zero whose sign could matter).
_clip: np.ufunc = (getattr(np, "_core", None) or np.core).umath.clip  # numpy 2 / 1.26


class Motion(Protocol):
    """A goal pose generator: ``motion(t)`` (n,) rad at ``t`` s since it started, and
    ``motion.block(ts)`` (len(ts), n) for many times at once, row for row the same bits."""

    def __call__(self, t: float) -> np.ndarray: ...

    def block(self, ts: np.ndarray) -> np.ndarray: ...


class _Oscillation:
    """Goal = DEFAULT + base·fade + Σ amplitude·sin(2πt/period + phase)·fade.

    ``offsets``: joint -> (amplitude rad, phase rad, bias rad); ``bias`` shifts a 1-cos wave
    (used by squat, which only folds one way) when non-zero.
    """

    def __init__(
        self, base: dict[str, float], offsets: dict[str, tuple[float, float, float]], period: float
    ) -> None:
        self.base = pose_array(base)
        self.amp = pose_array({k: v[0] for k, v in offsets.items()})
        self.phase = pose_array({k: v[1] for k, v in offsets.items()})
        self.one_sided = pose_array({k: v[2] for k, v in offsets.items()}) != 0
        self.w = 2 * math.pi / period
        self._any_one_sided = bool(self.one_sided.any())

    def __call__(self, t: float) -> np.ndarray:
        return self.block(np.array([t]))[0]

    def block(self, ts: np.ndarray) -> np.ndarray:
        """Goals (len(ts), n) at times ``ts`` (s): `DEFAULT + f·(base + amp·where(one_sided,
        (1 − cos x)/2, sin x))`, x = w·t + phase, f the fade-in (0 -> 1 over the first
        second, zero slope at both ends); elementwise, so a row is the same whatever the
        block (`Simulator.step` takes 32 cycles' goals at once). In place on this call's
        own arrays (a motion is shared between simulators); the cosine only where some
        joint is one-sided."""
        x = np.multiply.outer(self.w * ts, np.ones(N))
        np.add(x, self.phase, out=x)
        wave = np.sin(x)
        if self._any_one_sided:
            folded = np.cos(x, out=x)
            np.subtract(1, folded, out=folded)
            np.multiply(0.5, folded, out=folded)
            np.copyto(wave, folded, where=self.one_sided)
        np.multiply(self.amp, wave, out=wave)
        np.add(self.base, wave, out=wave)
        f = np.minimum(np.maximum(ts, 0.0), 1.0)
        f = f * f * (3 - 2 * f)  # smoothstep
        np.multiply(f[:, None], wave, out=wave)
        return np.add(DEFAULT, wave, out=wave)


class _Idle:
    def __call__(self, t: float) -> np.ndarray:
        return DEFAULT.copy()

    def block(self, ts: np.ndarray) -> np.ndarray:
        return np.tile(DEFAULT, (len(ts), 1))


MOTION_FUNCS: dict[str, Motion] = {
    "idle": _Idle(),
    "head_sweep": _Oscillation({}, {"head_y": (0.8, 0.0, 0.0)}, period=4.0),
    "wave": _Oscillation(
        {"r_arm_sh_r": 1.5, "r_arm_sh_p2": 1.5708},  # from -1.2: raised to 0.3 rad
        {"r_arm_el_y": (0.4, 0.0, 0.0), "r_arm_wr_r": (0.2, 0.0, 0.0)},
        period=2.0,
    ),
    "squat": _Oscillation(
        {},
        {
            "r_leg_hip_p": (0.6, 0.0, 1.0),
            "l_leg_hip_p": (-0.6, 0.0, 1.0),
            "r_leg_kn_p": (-1.2, 0.0, 1.0),
            "l_leg_kn_p": (1.2, 0.0, 1.0),
            "r_leg_an_p": (-0.6, 0.0, 1.0),
            "l_leg_an_p": (0.6, 0.0, 1.0),
            "r_arm_sh_p1": (0.6, 0.0, 1.0),
            "l_arm_sh_p1": (-0.6, 0.0, 1.0),
            "head_p": (0.2, 0.0, 1.0),
        },
        period=4.0,
    ),
    "twist": _Oscillation(
        {},
        {
            "torso_y": (0.4, 0.0, 0.0),
            "head_y": (-0.3, 0.0, 0.0),
            "r_arm_sh_p1": (0.3, 0.0, 0.0),
            "l_arm_sh_p1": (0.3, 0.0, 0.0),
        },
        period=4.0,
    ),
}


class Smoother:
    """Desired positions that follow a goal within velocity and acceleration limits.

    State: ``q`` (n,) rad, ``v`` (n,) rad/s (rows of one (3, n) array, updated in place).
    Each :meth:`update` moves one cycle towards the goal, feeding the goal's own velocity
    forward so that a smooth goal is tracked without lag and a jump in the goal (a new
    motion, an operator target) is reached smoothly.

    ``compiled``: run the numba kernel (`sim._kernel_impl.smooth`, the same bits) rather
    than numpy; None: the process default (`JOINTGUARD_KERNEL`, see `sim._kernel`).
    """

    def __init__(self, q0: np.ndarray, dt: float, compiled: bool | None = None) -> None:
        self._state = np.zeros((3, N))  # q, v, the previous clipped goal (kernel path)
        self.q, self.v = self._state[0], self._state[1]
        self.q[:] = q0
        self.dt = dt
        self._prev_goal: np.ndarray | None = None  # numpy path
        self._has_prev = False  # kernel path: row 2 of the state holds a goal
        # The limit arrays of `update`, computed once: the same expressions, the same values.
        self._two_amax, self._neg_vmax = 2 * AMAX, -VMAX
        self._neg_adt, self._adt = -AMAX * dt, AMAX * dt
        # dt as an array: a Python scalar operand costs a ufunc twice an array's; x / dt is
        # the same IEEE division either way. Work buffers reused every cycle.
        self._dt = np.full(N, dt)
        self._e, self._a, self._c = np.empty(N), np.empty(N), np.empty(N)
        kernel = (
            _kernel.DEFAULT if compiled is None else _kernel.load("numba" if compiled else "numpy")
        )
        _kernel.warm(kernel)
        self._smooth = None if kernel is None else kernel.smooth
        self._prm = np.stack(
            [LOWER, UPPER, self._two_amax, VMAX, self._neg_vmax, self._adt, self._neg_adt, self._dt]
        )

    @property
    def compiled(self) -> bool:
        """True when the numba kernel runs the update."""
        return self._smooth is not None

    def reset_goal_velocity(self) -> None:
        """Forget the previous goal (after a switch, the goal's jump is not a velocity)."""
        self._prev_goal = None
        self._has_prev = False

    def update(self, goal: np.ndarray) -> np.ndarray:
        """Move one cycle towards ``goal`` (n,) rad; returns ``q`` (updated in place).

        `v_target = sign(e)·min(√(2·amax·|e|), |e|/dt) + (goal − prev)/dt` clipped to
        ±vmax (e = goal − q, the goal clipped to the joint limits; no feed-forward right
        after a reset), `v += clip(v_target − v, ±amax·dt)`, `q = clip(q + v·dt)`; nothing
        moves when at rest on the goal.
        """
        if self._smooth is not None:
            self._smooth(goal, self._state, self._prm, self._has_prev)
            self._has_prev = True
            return self.q
        # count_nonzero rather than np.array_equal or .any()/.all(): their overhead dominates.
        q, v, dt = self.q, self.v, self._dt
        goal = _clip(goal, LOWER, UPPER)  # a new array: the next call's `prev`
        if np.count_nonzero(v) == 0 and np.count_nonzero(np.not_equal(goal, q)) == 0:
            self._prev_goal = goal  # at rest on the goal (idle, holding): nothing to do
            return q
        prev = self._prev_goal
        self._prev_goal = goal
        # In place in work buffers, one ufunc call per operation; positional `out` (a
        # keyword costs more), but np.minimum takes it only as a keyword.
        e = np.subtract(goal, q, self._e)
        abs_e = np.absolute(e, self._a)
        c = np.sqrt(np.multiply(self._two_amax, abs_e, self._c), self._c)
        np.minimum(c, np.divide(abs_e, dt, abs_e), out=c)
        np.multiply(np.sign(e, e), c, c)  # the correction
        if prev is not None:
            ff = np.subtract(goal, prev, e)
            np.add(c, np.divide(ff, dt, ff), c)
        _clip(c, self._neg_vmax, VMAX, c)  # v_target
        np.add(v, _clip(np.subtract(c, v, c), self._neg_adt, self._adt, c), v)
        _clip(np.add(q, np.multiply(v, dt, e), e), LOWER, UPPER, q)
        return q


#: s between the motion changes of the "switch" scenario (`switch_plan`).
SWITCH_PERIOD = 6.0


def switch_plan(seed: int, start: float, end: float) -> list[tuple[float, str]]:
    """The "switch" scenario: `(session time s, motion)` changes every `SWITCH_PERIOD` s
    from `start` until `end`, each to a different scripted motion (seeded order). A switch
    moves every joint the new motion uses at the command smoother's limits, legs
    included (teleop never moves the legs): calibration and the campaign need it."""
    from .config import MOTIONS

    rng = np.random.default_rng(seed + 104729)
    out: list[tuple[float, str]] = []
    current = "idle"
    t = start
    while t < end:
        current = str(rng.choice([m for m in MOTIONS if m != current]))
        out.append((t, current))
        t += SWITCH_PERIOD
    return out
