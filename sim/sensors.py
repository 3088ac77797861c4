"""What the servos report: the Perception layer's input, vectorised across joints.

Each control cycle, per joint (arrays (n,), :data:`sim.robot.JOINTS` order):

- position: true angle + encoder jitter (``position_noise`` counts std), rounded to the
  encoder count (2π / pulses per rev: 1.25e-5 rad for H54, 2.07e-5 rad for H42);
- velocity: true rate + noise, rounded to the velocity unit (1 motor rev/min over the
  gear ratio: 2.09e-4 rad/s for H54, 3.45e-4 rad/s for H42);
- torque: the servo's actuator force (what its current sensor measures) + noise, rounded to
  the current unit times the torque constant (0.077 / 0.072 / 0.016 N·m for 200 W / 100 W /
  20 W); with probability ``glitch_rate`` per sample a single-sample outlier of
  ``glitch_scale`` x U(0.2, 1) x torque limit, random sign, is added to it.

All draws come from one ``numpy.random.Generator`` and every cycle draws the same number of
values whatever happens, so a seed fixes the readings bit for bit.
"""

from __future__ import annotations

import numpy as np

from . import _kernel
from .config import SimConfig
from .robot import JOINTS


class SensorModel:
    """Turns true joint state into servo readings.

    ``compiled``: `read_state` runs the numba kernel (`sim._kernel_impl.sense`, the same
    bits) rather than numpy; None: the process default (`JOINTGUARD_KERNEL`).
    """

    def __init__(
        self, cfg: SimConfig, rng: np.random.Generator, compiled: bool | None = None
    ) -> None:
        self.cfg = cfg
        self.rng = rng
        sc = [j.servo_class for j in JOINTS]
        self.q_lsb = np.array([s.position_lsb for s in sc])
        self.qd_lsb = np.array([s.velocity_lsb for s in sc])
        self.tau_lsb = np.array([s.torque_lsb for s in sc])
        self.tau_limit = np.array([s.torque_limit for s in sc])
        self.n = len(JOINTS)
        self._lsb = np.stack([self.q_lsb, self.qd_lsb, self.tau_lsb])  # (3, n)
        self._inv_lsb = 1.0 / self._lsb
        sigma = np.array([[cfg.position_noise], [cfg.velocity_noise], [cfg.torque_noise]])
        # (3, n), not (3, 1): a broadcasting multiply costs ~3x on arrays this small.
        self._sigma = np.repeat(sigma, self.n, axis=1)
        self._true = np.empty((3, self.n))
        # Work buffers reused every cycle: the draws and the arithmetic are the same as with
        # fresh arrays (same Generator calls, same ufuncs in the same order), bit for bit.
        self._noise = np.empty((3, self.n))
        self._u = np.empty((3, self.n))
        self._scaled = np.empty((3, self.n))
        self._glitch = np.empty(self.n, dtype=bool)
        # Views and operands made once: row 0 of the uniforms (glitch occurs), the glitch
        # rate as an array (a Python scalar operand costs a ufunc twice an array's).
        self._u0 = self._u[0]
        self._true_rows = (self._true[0], self._true[1], self._true[2])
        self._rate = np.full(self.n, cfg.glitch_rate)
        self._normal, self._uniform = rng.standard_normal, rng.random
        kernel = (
            _kernel.DEFAULT if compiled is None else _kernel.load("numba" if compiled else "numpy")
        )
        self._sense = None if kernel is None else kernel.sense
        self._prm = np.concatenate([self._inv_lsb, self._sigma, self._lsb, self._rate[None]])

    def read(
        self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qd, tau) true, (n,) each -> measured (q rad, qd rad/s, tau N·m), new arrays."""
        true = self._true
        true[0], true[1], true[2] = q, qd, tau
        return self.read_true()

    def read_true(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Like `read`, with the true state already in `true` ((3, n): q, qd, tau rows)."""
        noise = self._normal(out=self._noise)
        u = self._uniform(out=self._u)  # glitch: occurs, size, sign
        # Noise in LSB, then rounding to the reading's quantum, all three signals at once
        # (positional `out`: a keyword costs more).
        scaled = np.multiply(self._true, self._inv_lsb, self._scaled)
        np.add(scaled, np.multiply(self._sigma, noise, noise), scaled)
        np.rint(scaled, scaled)  # what np.round does with decimals=0
        meas = np.multiply(scaled, self._lsb)  # new: the returned rows outlive this cycle
        if np.count_nonzero(np.less(self._u0, self._rate, self._glitch)):
            self._add_glitches(meas, u)
        return meas[0], meas[1], meas[2]  # indexing: 2.5x faster than unpacking

    def read_state(
        self,
        qpos: np.ndarray,
        qvel: np.ndarray,
        force: np.ndarray,
        idx: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Like `read`, of ``qpos[idx[0]]``, ``qvel[idx[1]]``, ``force[idx[2]]`` (MjData's
        arrays, ``idx`` (3, n) int64 addresses): the control cycle's one call."""
        if self._sense is None:
            true_q, true_qd, true_tau = self._true_rows
            qpos.take(idx[0], out=true_q, mode="clip")  # mode="clip": no index buffering
            qvel.take(idx[1], out=true_qd, mode="clip")
            force.take(idx[2], out=true_tau, mode="clip")
            return self.read_true()
        noise = self._normal(out=self._noise)
        u = self._uniform(out=self._u)
        meas = np.empty((3, self.n))  # new: the returned rows outlive this cycle
        if self._sense(qpos, qvel, force, idx, self._true, noise, self._u0, self._prm, meas):
            self._add_glitches(meas, u)
        return meas[0], meas[1], meas[2]  # indexing: 2.5x faster than unpacking

    def _add_glitches(self, meas: np.ndarray, u: np.ndarray) -> None:
        glitch = np.flatnonzero(np.less(self._u0, self._rate, self._glitch))
        sign = np.where(u[2, glitch] < 0.5, -1.0, 1.0)
        size = (0.2 + 0.8 * u[1, glitch]) * sign * self.cfg.glitch_scale
        meas[2, glitch] += size * self.tau_limit[glitch]

    @property
    def true(self) -> np.ndarray:
        """(3, n) buffer of the true (q rad, qd rad/s, tau N·m) that `read_true` measures."""
        return self._true
