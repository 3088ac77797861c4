"""The generalized-momentum observer (De Luca; Haddadin et al. 2017), vectorised per joint.

Inputs per cycle `k`, each `(n,)`: the measured torque `τ_k` (N·m), and from a dynamic
model of the robot (`sim.dynamics` for the simulated one) the joints' generalized momentum
`p_k = (M(q) q̇)_joints` (N·m·s) and `β_k` (N·m), the cycle's mean of
`c(q, q̇) + D q̇ − Ṁ q̇` (plus the model's servo-lag and ground terms), so that

    ṗ = τ + τ_ext − β.

Observer (continuous): `ṙ = K (τ_ext − r)`, i.e. `r = K (p − p_0 − ∫(τ − β + r) dt)`.
Discretised exactly for an input constant over each cycle (stable for any gain `K > 0`):

    e_k = (p_k − p_{k−1}) / dt − τ̃_k + β_k      (the cycle's external-torque estimate)
    r_k = a · r_{k−1} + (1 − a) · e_k,          a = exp(−K · dt)

`τ̃_k` is a centred running median of `w = residual_median` torque samples (odd): the
sensors' single-sample glitches (tens of N·m) never reach `r`. Centring costs
`d = (w − 1) / 2` cycles: the residual output at step `k` is the observer's value for
cycle `k − d` (`p`, `β` are delayed to match). `w = 1`: no median, no delay.

Servo gate (optional, no delay): with the servo law fitted per joint,
`τ_pred = clip(kp (q_des − q) − kv q̇, ±limit)` (what a position servo's torque is, apart
from noise), a
reading with `|τ_k − τ_pred,k| > gate_j` is a glitch and `τ_pred,k` stands in for it, at
most `MAX_GATED` cycles in a row (a servo pinned at its torque limit is then believed). It
runs before the median, so `median = 1` gives a glitch-free residual without delay. A
reading is only taken for a glitch if it is also farther than the gate from the previous
kept reading: a servo pinned at its torque limit departs from the (unclipped) law, not
from its previous reading.

The servo law's torque (`torque = "servo"`, needs the gate): the observer integrates
`τ_pred` rather than the reading wherever the reading is within the gate of it, and the
gated reading elsewhere (a glitch: `τ_pred` again; a law wrong for a while, e.g. a servo
pinned at its limit: the reading). A position servo's torque is its law of the encoder
readings, whose noise (a few encoder counts times `kp`) is a fraction of the current
reading's quantum: an impact's momentum stands out of a much quieter residual.

A joint's flag: `|r_k| > L_j,k`, its limit `L = margin · threshold_j` (N·m, per joint,
fitted on contact-free runs by `jointguard calibrate`). The adaptive limit (option, factor
`c = residual_adaptive > 0`): with `P_j,k` the largest `|r_j|` of the `W` outputs before
cycle `k − G` (`W` = `residual_adaptive_window` / dt, `G` = `residual_adaptive_guard` / dt;
none before `W + G` outputs exist),
`L_j,k = min(margin · threshold_j, max(floor, c · P_j,k))` unless some joint is in a
grace at `k` (a commanded change, `detector.command`), where `L` stays static. The static
threshold is set by the worst calibrated motion; a joint whose residual has stayed low
for `W` (rest, a slow motion) flags a rise `c` times its recent level, while the model's
error grows with the motion and the commanded changes that make it jump are in a grace.

Non-finite input (τ, p or β of a joint, or of any sample inside its median window): that
joint's update is skipped, its `r` is held, its flag is False, and its next finite cycle
only re-anchors `p_{k−1}` (no `e` across the gap): the observer state never holds a NaN.
Streaming (`ResidualObserver.step`) and batch (`residual_series`) run the same element-wise
operations in the same order: identical bit for bit.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from scipy.ndimage import maximum_filter1d

from . import _kernel
from .arrays import check_sample

if TYPE_CHECKING:
    from .config import ResidualTorque

__all__ = [
    "MAX_GATED",
    "RecentPeak",
    "ResidualObserver",
    "adaptive_limit",
    "gate_torque",
    "median_window",
    "recent_peak",
    "residual_limit",
    "residual_series",
    "servo_torque",
]

#: Readings replaced in a row at most by the servo gate (glitches are single samples; two in a
#: row on a joint happen about once a minute over 29 joints, three about once in 10 hours).
MAX_GATED = 2


def gate_torque(
    tau: np.ndarray, pred: np.ndarray, kept: np.ndarray, gate: np.ndarray, run: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`(τ̃, kept', run')`: `τ` with glitches replaced by `pred`, the last reading let
    through, and the number of readings replaced in a row.

    A glitch is a reading farther than `gate` both from the servo law `pred` and from the
    last reading let through `kept` (a law that is wrong for a while, e.g. lowered gains,
    departs slowly from the readings), unless `MAX_GATED` readings in a row were replaced."""
    with np.errstate(invalid="ignore"):
        bad = (np.abs(tau - pred) > gate) & (np.abs(tau - kept) > gate) & (run < MAX_GATED)
        keep = ~bad & np.isfinite(tau)
    return np.where(bad, pred, tau), np.where(keep, tau, kept), np.where(bad, run + 1, 0)


def servo_torque(tau: np.ndarray, pred: np.ndarray, gated: np.ndarray, gate: np.ndarray):
    """The observer's torque with `torque = "servo"`: the law `pred` where the reading `tau`
    is within `gate` of it, the gated reading `gated` elsewhere (NaN readings stay NaN)."""
    with np.errstate(invalid="ignore"):
        return np.where(np.abs(tau - pred) <= gate, pred, gated)


class _Servo:
    """The gate's servo law: per-joint `kp`, `kv` (N·m/rad, N·m·s/rad), `gate` (N·m) and
    the servo's torque `limit` (N·m; None: unlimited); `torque` "servo": the law is the
    observer's torque (`servo_torque`)."""

    def __init__(self, gate, kp, kv, limit=None, torque: ResidualTorque = "reading") -> None:
        self.use_law = torque == "servo"
        self.gate = np.asarray(gate, dtype=float)
        self.kp = np.asarray(kp, dtype=float)
        self.kv = np.asarray(kv, dtype=float)
        self.limit = None if limit is None else np.asarray(limit, dtype=float)
        # The compiled step's (4, n): gate, kp, kv, limit (inf: unlimited, the same law).
        inf = np.full(self.gate.shape, np.inf)
        self.packed = np.ascontiguousarray(
            np.stack([self.gate, self.kp, self.kv, inf if self.limit is None else self.limit])
        )

    def predict(self, q, qd, q_des) -> np.ndarray:
        with np.errstate(invalid="ignore"):
            law = self.kp * (q_des - q) - self.kv * qd
            if self.limit is not None:
                law = np.minimum(np.maximum(law, -self.limit), self.limit)
            return law


_NO_SERVO = np.zeros((4, 1))  # the compiled step's servo terms when the gate is off


def median_window(x: np.ndarray) -> np.ndarray:
    """Median over axis 0 of an odd-length stack `(w, ...)` (an exact selection)."""
    if x.shape[0] == 1:
        return x[0]
    if x.shape[0] == 3:
        a, b, c = x[0], x[1], x[2]
        return np.maximum(np.minimum(a, b), np.minimum(np.maximum(a, b), c))
    return np.median(x, axis=0)


class ResidualObserver:
    """Streaming momentum observer for `n` joints (state: vectors of `(n,)`).

    `gain` K (1/s), `median` w (odd), `dt` (s). See the module docstring.
    """

    def __init__(
        self,
        n: int,
        gain: float,
        median: int,
        dt: float,
        gate: np.ndarray | None = None,
        servo_kp: np.ndarray | None = None,
        servo_kv: np.ndarray | None = None,
        servo_limit: np.ndarray | None = None,
        *,
        torque: ResidualTorque = "reading",
        compiled: bool = False,
    ) -> None:
        self.n = int(n)
        self.servo = None if gate is None else _Servo(gate, servo_kp, servo_kv, servo_limit, torque)
        self._run = np.zeros(self.n, dtype=np.int64)
        self._kept = np.full(self.n, np.nan)  # last reading the gate let through (or its stand-in)
        self.median = int(median)
        self._buf = np.full((3, self.median, self.n), np.nan)  # τ, p, β; oldest first
        self._count = 0
        self.set_gain(gain, dt)
        self._impl = _kernel.active() if compiled else None
        # r, p_{k-1}, has_prev (1.0 / 0.0): one array, updated in place by the compiled step.
        self._state = np.zeros((3, self.n))

    @property
    def r(self) -> np.ndarray:
        """`(n,)` N·m: the observer's latest output (a view of its state)."""
        return self._state[0]

    def set_gain(self, gain: float, dt: float) -> None:
        """Change K or dt from the next cycle on; the observer state is kept."""
        self.gain, self.dt = float(gain), float(dt)
        self.a = math.exp(-self.gain * self.dt)

    def set_servo(
        self,
        gate=None,
        servo_kp=None,
        servo_kv=None,
        servo_limit=None,
        *,
        torque: ResidualTorque = "reading",
    ) -> None:
        """Change the servo gate (and the observer's torque) from the next cycle on (None:
        off)."""
        self.servo = None if gate is None else _Servo(gate, servo_kp, servo_kv, servo_limit, torque)

    def step(
        self,
        tau: np.ndarray,
        p: np.ndarray,
        beta: np.ndarray,
        q: np.ndarray | None = None,
        qd: np.ndarray | None = None,
        q_des: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Push one cycle; returns `(r, valid)`: `r` (n,) N·m for cycle `k − d` (a copy),
        `valid` (n,) bool, whether each joint's observer was updated this step. `q`, `qd`,
        `q_des` (n,) feed the servo gate (when it is on)."""
        self._count += 1
        if self._impl is not None:
            return self._step_compiled(tau, p, beta, q, qd, q_des)
        if self.servo is not None:
            pred = self.servo.predict(q, qd, q_des)
            gated, self._kept, self._run = gate_torque(
                tau, pred, self._kept, self.servo.gate, self._run
            )
            tau = servo_torque(tau, pred, gated, self.servo.gate) if self.servo.use_law else gated
        buf = self._buf
        buf[:, :-1] = buf[:, 1:]
        buf[0, -1], buf[1, -1], buf[2, -1] = tau, p, beta
        d = (self.median - 1) // 2
        r, p_prev, has_prev = self._state
        with np.errstate(invalid="ignore"):
            valid = np.isfinite(buf[0]).all(axis=0) & np.isfinite(buf[1:, -1 - d]).all(axis=0)
            if self._count < self.median:
                valid = np.zeros(self.n, dtype=bool)
            tau_med = median_window(buf[0])
            pc, bc = buf[1, -1 - d], buf[2, -1 - d]
            upd = valid & (has_prev != 0.0)
            e = (pc - p_prev) / self.dt - tau_med + bc
            r[:] = np.where(upd, self.a * r + (1.0 - self.a) * e, r)
        p_prev[:] = np.where(valid, pc, p_prev)
        has_prev[:] = valid
        return r.copy(), valid

    def _step_compiled(self, tau, p, beta, q, qd, q_des) -> tuple[np.ndarray, np.ndarray]:
        """`step` in one call of the compiled `observer_step` (the same values)."""
        servo = self.servo
        if servo is None:
            mode, packed = 0, _NO_SERVO
            x = np.stack([tau, tau, tau, tau])  # only τ is read
        else:
            mode, packed = (2 if servo.use_law else 1), servo.packed
            x = np.stack([q, qd, tau, q_des])
        r, valid = np.empty(self.n), np.empty(self.n, dtype=bool)
        assert self._impl is not None
        self._impl.observer_step(
            x, np.ascontiguousarray(p), np.ascontiguousarray(beta), packed, mode, MAX_GATED,
            self._buf, self._kept, self._run, self._state, self._count, self.a, self.dt, r, valid,
        )  # fmt: skip
        return r, valid


def residual_series(
    tau: np.ndarray,
    p: np.ndarray,
    beta: np.ndarray,
    gain: float,
    median: int,
    dt: float,
    gate: np.ndarray | None = None,
    servo_kp: np.ndarray | None = None,
    servo_kv: np.ndarray | None = None,
    servo_limit: np.ndarray | None = None,
    q: np.ndarray | None = None,
    qd: np.ndarray | None = None,
    q_des: np.ndarray | None = None,
    *,
    torque: ResidualTorque = "reading",
) -> tuple[np.ndarray, np.ndarray]:
    """`(r, valid)`, each `(T, n)`, over a whole run: `ResidualObserver.step` row by row,
    with the element-wise work done on whole arrays (the recursions are loops of `(n,)`
    vector operations). The gate's arguments as in `ResidualObserver`; `q, qd, q_des`
    `(T, n)` when it is on. With the compiled kernel (`detector._kernel`) the whole run is
    one compiled pass (`residual_run`), giving the same values."""
    n_cycles, n = tau.shape
    w = int(median)
    a = math.exp(-float(gain) * float(dt))
    impl = _kernel.active()
    if impl is not None:
        r_out, valid = np.empty((n_cycles, n)), np.empty((n_cycles, n), dtype=bool)
        if gate is None:
            mode, packed = 0, _NO_SERVO
            q = qd = q_des = tau  # only τ is read
        else:
            servo = _Servo(gate, servo_kp, servo_kv, servo_limit, torque)
            mode, packed = (2 if servo.use_law else 1), servo.packed

        def c(x):  # what numpy broadcasts, as the kernel's (T, n) arrays
            return np.ascontiguousarray(np.broadcast_to(x, (n_cycles, n)), dtype=float)

        impl.residual_run(
            c(q), c(qd), c(tau), c(q_des), c(p), c(beta), packed, mode, MAX_GATED, w, a,
            float(dt), r_out, valid,
        )  # fmt: skip
        return r_out, valid
    if gate is not None:
        servo = _Servo(gate, servo_kp, servo_kv, servo_limit)
        pred = servo.predict(q, qd, q_des)
        gated = np.empty_like(tau)
        run = np.zeros(n, dtype=np.int64)
        kept = np.full(n, np.nan)
        for k in range(n_cycles):
            gated[k], kept, run = gate_torque(tau[k], pred[k], kept, servo.gate, run)
        tau = servo_torque(tau, pred, gated, servo.gate) if torque == "servo" else gated
    d = (w - 1) // 2
    r_out = np.zeros((n_cycles, n))
    valid = np.zeros((n_cycles, n), dtype=bool)
    if n_cycles < w:
        return r_out, valid
    with np.errstate(invalid="ignore"):
        # Window ending at cycle k (k >= w-1) serves step k; its centre is k - d.
        stack = np.stack([tau[i : n_cycles - w + 1 + i] for i in range(w)])  # (w, T-w+1, n)
        fin_tau = np.isfinite(stack).all(axis=0)
        pc = p[d : n_cycles - w + 1 + d]
        bc = beta[d : n_cycles - w + 1 + d]
        v = fin_tau & np.isfinite(pc) & np.isfinite(bc)
        tau_med = median_window(stack)
        valid[w - 1 :] = v
        # p_{k-1} is the last valid centre, used only when the previous step was valid.
        p_prev = np.zeros_like(pc)
        p_prev[1:] = pc[:-1]
        has_prev = np.zeros_like(v)
        has_prev[1:] = v[:-1]
        upd = v & has_prev
        e = (pc - p_prev) / dt - tau_med + bc
    r = np.zeros(n)
    for i in range(len(e)):
        r = np.where(upd[i], a * r + (1.0 - a) * e[i], r)
        r_out[w - 1 + i] = r
    return r_out, valid


def residual_flags(r: np.ndarray, valid: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """`(…, n)` bool: `valid & (|r| > limit)` (`residual_limit`)."""
    return valid & (np.abs(r) > limit)


class RecentPeak:
    """Streaming `P`: the largest |r| of each joint over `cycles` outputs, leaving out the
    newest `guard` of them."""

    def __init__(self, n: int, cycles: int, guard: int = 0) -> None:
        self.cycles, self.guard = int(cycles), int(guard)
        self._buf = np.zeros((self.cycles + self.guard, int(n)))
        self._i = 0
        self._count = 0

    def peak(self) -> np.ndarray | None:
        """`(n,)` N·m, or None while fewer than `cycles + guard` outputs were pushed."""
        size = len(self._buf)
        if self._count < size:
            return None
        if not self.guard:
            return self._buf.max(axis=0)
        # The oldest `cycles` rows of the ring, from the next write on: at most two slices
        # (no index array per cycle).
        a, b = self._i, self._i + self.cycles
        if b <= size:
            return self._buf[a:b].max(axis=0)
        return np.maximum(self._buf[a:].max(axis=0), self._buf[: b - size].max(axis=0))

    def push(self, r: np.ndarray) -> None:
        self._buf[self._i] = np.abs(r)
        self._advance()

    def _advance(self) -> None:
        self._i = (self._i + 1) % len(self._buf)
        self._count += 1

    def limit_step(
        self, impl, r: np.ndarray, valid: np.ndarray, static: np.ndarray, c: float, floor: float,
        adapt: bool,
    ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """`(limit, flag)` of this cycle and `r` pushed, in one call of the compiled kernel
        `impl` (`limit_step`): the adaptive limit from `peak()` where `adapt` (no grace),
        else `static`; the same values as `peak`, `push`, `adaptive_limit`."""
        limit, flag = np.empty(len(static)), np.empty(len(static), dtype=bool)
        have = self._count >= len(self._buf)
        impl.limit_step(
            self._buf, self._i, have, self.cycles, np.ascontiguousarray(r), valid, static, c,
            floor, adapt, limit, flag,
        )  # fmt: skip
        self._advance()
        return limit, flag


def recent_peak(r: np.ndarray, cycles: int, guard: int = 0) -> np.ndarray:
    """`(T, n)`: `P` of every cycle of a run (`RecentPeak.peak` before each push): the
    largest |r| over cycles `k − guard − cycles .. k − guard − 1`; NaN for the first
    `cycles + guard` cycles."""
    out = np.full(r.shape, np.nan)
    lag = cycles + guard
    if len(r) > lag:
        # The running max over [j − cycles + 1, j], served to k = j + guard + 1.
        run = maximum_filter1d(np.abs(r), size=cycles, axis=0, origin=(cycles - 1) // 2)
        out[lag:] = run[cycles - 1 : len(r) - guard - 1]
    return out


def adaptive_limit(static: np.ndarray, peak: np.ndarray, c: float, floor: float) -> np.ndarray:
    """The adaptive limit where it applies: `min(static, max(floor, c · peak))`."""
    return np.minimum(static, np.maximum(floor, c * peak))


def residual_limit(
    static: np.ndarray, peak: np.ndarray | None, grace: np.ndarray | None, c: float, floor: float
) -> np.ndarray:
    """The limit `L` on |r|, `(…, n)`: `static` (`margin · threshold`, `(n,)`), lowered to
    `adaptive_limit` where `peak` is finite and no joint is in grace (`grace` `(…,)` bool,
    None: none). `peak` None or `c` 0: `static` as it is."""
    if peak is None or c == 0:
        return static
    with np.errstate(invalid="ignore"):
        low = adaptive_limit(static, peak, c, floor)
        use = np.isfinite(peak)
    if grace is not None:
        use &= ~np.asarray(grace)[..., None]
    return np.where(use, low, static)


def fuse_modes(conditions_flag: np.ndarray, residual_flag: np.ndarray, mode: str) -> np.ndarray:
    """The final flag of `mode` from the paper's final flag and the residual's."""
    if mode == "conditions":
        return conditions_flag
    if mode == "residual":
        return residual_flag.copy()
    if mode == "either":
        return conditions_flag | residual_flag
    if mode == "both":
        return conditions_flag & residual_flag
    raise ValueError(f"unknown mode {mode!r}")


def check_terms(name: str, x: object, shape: tuple[int, ...], mode: str) -> np.ndarray:
    """`momentum` / `beta` as float64 of `shape`, or a ValueError naming the problem."""
    if x is None:
        raise ValueError(
            f"{name} is required with mode={mode!r} (the momentum residual): pass momentum= "
            "and beta= from the robot's dynamic model (sim.dynamics)"
        )
    return check_sample(name, x, shape)


def check_threshold(threshold: tuple[float, ...] | None, n: int) -> np.ndarray | None:
    """The per-joint threshold as `(n,)`, or a ValueError if its length is not `n`."""
    if threshold is None:
        return None
    if len(threshold) != n:
        raise ValueError(
            f"residual_threshold has {len(threshold)} entries but the detector has {n} joints"
        )
    return np.asarray(threshold, dtype=float)


def servo_settings(cfg, n: int) -> tuple[np.ndarray | None, ...]:
    """`(gate, kp, kv, limit)` of `cfg` as `(n,)` arrays (all None when the gate is off;
    `limit` None when not given); a ValueError if their length is not `n`."""
    if cfg.residual_gate is None:
        return None, None, None, None
    if len(cfg.residual_gate) != n:
        raise ValueError(
            f"residual_gate has {len(cfg.residual_gate)} entries but the detector has {n} joints"
        )
    limit = cfg.residual_servo_limit
    return (
        *(
            np.asarray(v, dtype=float)
            for v in (cfg.residual_gate, cfg.residual_servo_kp, cfg.residual_servo_kv)
        ),
        None if limit is None else np.asarray(limit, dtype=float),
    )
