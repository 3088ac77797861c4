"""The streaming detector: one control cycle at a time (spec §2-4, §6-7)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from . import _kernel
from .arrays import check_sample
from .command import NEVER, changes_held, grace_boost, grace_cycles, trigger
from .config import MAX_HAMPEL_WINDOW, DetectorConfig
from .identify import identify
from .output import Series, StepOutput, empty_arrays
from .residual import (
    RecentPeak,
    ResidualObserver,
    adaptive_limit,
    check_terms,
    check_threshold,
    fuse_modes,
    residual_flags,
    servo_settings,
)
from .sliding import SlidingHampel
from .window import WindowStats, finish, window_stats

__all__ = ["Detector", "as_joint_ids", "check_sample"]


def as_joint_ids(joint_ids: Sequence[int] | np.ndarray | None, n_joints: int) -> np.ndarray:
    """Validated `(n,)` int array of joint IDs (default 0..n-1)."""
    if joint_ids is None:
        return np.arange(n_joints)
    ids = np.asarray(joint_ids)
    if ids.shape != (n_joints,) or not np.issubdtype(ids.dtype, np.integer):
        raise ValueError(f"joint_ids must be {n_joints} integers, got {joint_ids!r}")
    if len(set(ids.tolist())) != n_joints:
        raise ValueError("joint_ids must be unique")
    return ids


class Detector:
    """Collision detector for `n_joints` joints, fed one control cycle at a time.

    Holds the last `2·window` samples. Thresholds are computed from a window of
    `window` past samples (never the current one): every cycle (`sliding`) or
    every `window` cycles (`block`). See docs/detector.md for the mapping to
    the paper and for what a live `reconfigure` does.
    """

    def __init__(
        self,
        cfg: DetectorConfig | None = None,
        n_joints: int = 29,
        joint_ids: Sequence[int] | np.ndarray | None = None,
    ) -> None:
        if isinstance(n_joints, bool) or not isinstance(n_joints, int | np.integer):
            raise ValueError(f"n_joints must be an integer, got {n_joints!r}")
        if n_joints < 1:
            raise ValueError(f"n_joints must be >= 1, got {n_joints}")
        self._n = int(n_joints)
        self._ids = as_joint_ids(joint_ids, self._n)
        self._cfg = cfg if cfg is not None else DetectorConfig()
        if not isinstance(self._cfg, DetectorConfig):
            raise ValueError(f"cfg must be a DetectorConfig, got {type(cfg).__name__}")
        # The compiled kernel (detector._kernel) or None for the numpy path, for life.
        self._impl = _kernel.active()
        _kernel.warm()
        self._kprm = _kernel.params(self._cfg)
        self._alloc(self._cfg.window)
        self._obs: ResidualObserver | None = None
        self._peak: RecentPeak | None = None
        self._setup_residual(self._cfg)

    def _alloc(self, window: int) -> None:
        self._cap = 2 * window
        # Stored twice over so that the newest `cap` samples are one contiguous slice.
        self._hist = np.full((4, self._n, 2 * self._cap), np.nan)
        self._w = -1  # column of the newest sample
        self._count = 0  # samples held since start (or since the window changed)
        self._stats: WindowStats | None = None
        self._stale = True
        self._sliding = SlidingHampel(self._n, window, self._cfg.hampel_window, self._cap)
        # The kernel's held window results (see detector/_kernel_impl.py).
        self._kstf = np.zeros((self._n, 8))
        self._ksti = np.zeros((self._n, 2), dtype=np.int64)
        self._kcmed = np.zeros((self._n, 2 * self._cap))  # centred local statistics
        self._kcmad = np.zeros((self._n, 2 * self._cap))
        self._kfresh = 0  # first sample whose centred statistics the kernel computed
        self._klastbad = np.full(self._n, -1, dtype=np.int64)  # newest non-finite sample
        self._kcsort = np.zeros((self._n, MAX_HAMPEL_WINDOW))  # sorted torque neighbourhoods
        self._kcsend = np.full(self._n, -1, dtype=np.int64)
        # Block maxima of the samples' T1, T2 and range terms (sliding updates).
        self._kvmax = np.full((self._n, window + 1, 6), -np.inf)
        self._kends(self._cfg.hampel_window)
        # Each joint's newest commanded change (a cycle; spec §9), kept from cycle to cycle
        # by both paths: a grace may reach farther back than the samples held.
        self._changes = np.full(self._n, NEVER, dtype=np.int64)

    def _kends(self, hampel_window: int) -> None:
        """The kernel's stores of sliding windows, reset by any reconfigure: truncated-window
        statistics and the last window's filled torque."""
        h = max(1, (hampel_window - 1) // 2)
        self._kemed = np.zeros((self._n, self._cap, h))
        self._kemad = np.zeros((self._n, self._cap, h))
        self._kestart = np.full(self._n, _kernel.NO_RUN, dtype=np.int64)
        # Per joint: the sorted filled torque of the last sliding window, and that window.
        self._kfwin = np.zeros((2 * self._n, self._cap))

    @property
    def cfg(self) -> DetectorConfig:
        return self._cfg

    @property
    def n_joints(self) -> int:
        return self._n

    @property
    def joint_ids(self) -> np.ndarray:
        return self._ids

    @property
    def samples_held(self) -> int:
        """Cycles seen since start-up (or since the window was last changed)."""
        return self._count

    def reset(self) -> None:
        """Forget all samples: start-up begins again."""
        self._alloc(self._cfg.window)
        self._obs = self._peak = None
        self._setup_residual(self._cfg)

    def _setup_residual(self, cfg: DetectorConfig) -> None:
        """The momentum observer for a residual mode: kept across changes of gain, dt,
        margin or thresholds, new (re-anchored) when the median changes; none otherwise."""
        thr = check_threshold(cfg.residual_threshold, self._n)
        self._static = None if thr is None else cfg.residual_margin * thr  # margin · threshold
        if self._static is not None:
            self._static.setflags(write=False)  # every cycle's `residual_limit` may be it
        servo = servo_settings(cfg, self._n)
        cycles = cfg.adaptive_cycles if cfg.uses_residual else 0
        guard = cfg.adaptive_guard_cycles
        if not cycles:
            self._peak = None
        elif self._peak is None or (self._peak.cycles, self._peak.guard) != (cycles, guard):
            # P from the next `cycles + guard` outputs on
            self._peak = RecentPeak(self._n, cycles, guard)
        if not cfg.uses_residual:
            self._obs = None
        elif self._obs is None or self._obs.median != cfg.residual_median:
            self._obs = ResidualObserver(
                self._n, cfg.residual_gain, cfg.residual_median, cfg.dt, *servo,
                torque=cfg.residual_torque, compiled=self._impl is not None,
            )  # fmt: skip
        else:
            self._obs.set_gain(cfg.residual_gain, cfg.dt)
            self._obs.set_servo(*servo, torque=cfg.residual_torque)

    def _limit(
        self, r: np.ndarray, valid: np.ndarray, own: np.ndarray | None, q_des: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """This cycle's limit on |r| (`residual_limit`, the same values) and the residual's
        flag; pushes `r` into the recent peak. `own`: the numpy path's grace mask of the
        cycle (None: no grace); the kernel reads the grace off the stored commands and
        this cycle's `q_des`."""
        static = self._static
        if static is None:  # never: a residual mode's config requires the threshold
            raise RuntimeError("residual observer without a residual_threshold")
        cfg = self._cfg
        if self._peak is None:
            return static, residual_flags(r, valid, static)
        if self._impl is not None:
            grace = cfg.grace > 0 and self._impl.grace_any(
                self._hist, self._w, q_des, self._changes, self._count, *self._kprm
            )
            c, floor = cfg.residual_adaptive, cfg.residual_adaptive_floor
            return self._peak.limit_step(self._impl, r, valid, static, c, floor, not grace)
        peak = self._peak.peak()
        self._peak.push(r)
        if peak is None or (own is not None and own.any()):
            return static, residual_flags(r, valid, static)
        limit = adaptive_limit(static, peak, cfg.residual_adaptive, cfg.residual_adaptive_floor)
        return limit, residual_flags(r, valid, limit)

    def _own_grace(self, q_des: np.ndarray, k: int) -> np.ndarray:
        """`(n,)` bool: the joints in their own grace at cycle `k` (spec §9), noting this
        cycle's commanded changes (call once a cycle, before pushing it; the numpy path)."""
        p3, p2, p1 = self._latest(3)[3].T
        self._changes[trigger(p3, p2, p1, q_des, self._cfg)] = k
        return self._changes > k - grace_cycles(self._cfg)

    def reconfigure(self, cfg: DetectorConfig) -> None:
        """Apply new settings from the next cycle on, keeping the stored samples.

        A new `window` keeps the newest samples (up to twice the new window) and
        restarts the cycle count at their number: the detector then behaves
        exactly like a fresh one fed those samples, so it is ready again at once
        if it holds enough of them and re-enters start-up otherwise. Any other
        change recomputes the thresholds of the current window at the next cycle.
        """
        if not isinstance(cfg, DetectorConfig):
            raise ValueError(f"cfg must be a DetectorConfig, got {type(cfg).__name__}")
        check_threshold(cfg.residual_threshold, self._n)  # refuse before changing anything
        servo_settings(cfg, self._n)
        if cfg.window != self._cfg.window:
            keep = min(self._count, self._cap, 2 * cfg.window)
            kept = self._latest(keep) if keep else None
            self._alloc(cfg.window)
            if kept is not None:
                for j in range(keep):  # once per reconfigure, not on the hot path
                    self._push(kept[:, :, j])
        if cfg.hampel_window != self._cfg.hampel_window:
            self._sliding = SlidingHampel(self._n, cfg.window, cfg.hampel_window, self._cap)
        self._setup_residual(cfg)
        self._cfg = cfg
        self._kprm = _kernel.params(cfg)
        self._kfresh = self._count
        self._kcsend[:] = -1
        self._kends(cfg.hampel_window)
        self._stale = True
        # The commanded changes judged anew by the new settings, as far back as held.
        held = self._latest(min(self._count, self._cap))[3]
        self._changes = changes_held(held, self._count, cfg)

    def _start_at(self, k0: int) -> None:
        """Make this fresh kernel detector's next cycle `k0`, with nothing before it (as
        if every earlier sample were missing): a segment of a batch run
        (`detector.segments`)."""
        if self._count != 0 or self._impl is None:
            raise RuntimeError("_start_at needs a fresh detector on the kernel path")
        self._count = self._kfresh = k0
        self._klastbad[:] = k0 - 1

    def _latest(self, length: int, offset: int = 0) -> np.ndarray:
        """(4, n, length) samples, oldest first, ending `offset` samples before the newest."""
        end = self._w + self._cap + 1 - offset
        return self._hist[:, :, end - length : end]

    def _push(self, sample: np.ndarray) -> None:
        self._w = (self._w + 1) % self._cap
        self._hist[:, :, self._w] = sample
        self._hist[:, :, self._w + self._cap] = sample
        if self._impl is not None:  # the kernel's record of non-finite samples
            self._klastbad[~np.isfinite(sample).all(axis=0)] = self._count
        self._count += 1

    def _sliding_stats(self, k: int) -> WindowStats:
        win = self._latest(self._cfg.window)
        pos, vel, tau, des = win
        valid = np.isfinite(win).all(axis=0)
        if not valid.all():
            self._sliding.invalidate()
            return window_stats(pos, vel, tau, des, self._cfg, valid)
        if self._sliding.usable(k):
            med, mad = self._sliding.compute(win[2], self._w, k)
            return finish(pos, vel, tau, des, med, mad, self._cfg)
        stats = window_stats(pos, vel, tau, des, self._cfg)
        self._sliding.prime(stats.hampel_median, stats.hampel_mad, self._w, k)
        return stats

    def step(
        self,
        q: object,
        qd: object,
        tau: object,
        q_des: object,
        *,
        momentum: object = None,
        beta: object = None,
    ) -> StepOutput:
        """One control cycle: `Pc, Vc, Tc, Pd`, each `(n,)` (rad, rad/s, N·m, rad).

        `momentum` (N·m·s) and `beta` (N·m), `(n,)`: the joints' generalized momentum and
        the model's β of the cycle (`sim.dynamics`); required in the residual modes,
        ignored in mode "conditions".
        """
        shape = (self._n,)
        sig = [
            check_sample("q", q, shape),
            check_sample("qd", qd, shape),
            check_sample("tau", tau, shape),
            check_sample("q_des", q_des, shape),
        ]
        cfg, k, m = self._cfg, self._count, self._cfg.window
        # The numpy path's grace mask, once a cycle (noting the cycle's commanded changes),
        # for the adaptive limit and the conditions; the kernel notes and reads its own.
        own = None
        if cfg.grace > 0 and self._impl is None:
            own = self._own_grace(sig[3], k)
        res = None
        if self._obs is not None:
            mom = check_terms("momentum", momentum, shape, cfg.mode)
            bet = check_terms("beta", beta, shape, cfg.mode)
            r, valid = self._obs.step(sig[2], mom, bet, sig[0], sig[1], sig[3])
            rfault = ~(np.isfinite(mom) & np.isfinite(bet))
            limit, flag = self._limit(r, valid, own, sig[3])
            res = (r, flag, rfault, limit)
        if self._impl is not None:
            out = _kernel.unpack(self._run_kernel([s[None] for s in sig]), 0)
            _with_residual(out, res, cfg.mode, k >= m)
            return StepOutput(ready=k >= m, joint_ids=self._ids, **out)
        cur = np.stack(sig)
        if k < m:
            arrays = empty_arrays(shape)
            arrays["fault"] = ~np.isfinite(cur).all(axis=0)
            _with_residual(arrays, res, cfg.mode, False)
            self._push(cur)
            return StepOutput(ready=False, joint_ids=self._ids, **arrays)
        phase = 0 if cfg.update == "sliding" else k % m
        if cfg.update == "sliding":
            self._stats = self._sliding_stats(k)
        elif phase == 0 or self._stale or self._stats is None:
            win = self._latest(m, phase)
            finite = np.isfinite(win).all(axis=0)
            self._stats = window_stats(win[0], win[1], win[2], win[3], cfg, finite)
        self._stale = False
        st = self._stats
        prev = self._latest(1)[:, :, 0]
        grace = None if own is None else (own, grace_boost(own, cfg))
        out = identify(cur, prev, st.raw, st.ready, st.filtered_median, cfg, grace)
        self._push(cur)
        _with_residual(out, res, cfg.mode, True)
        return StepOutput(
            ready=True,
            outliers=np.where(st.ready, st.outliers, 0),
            ranges=np.where(st.ready[:, None], st.ranges, 0.0),
            filtered_torque=np.where(st.ready, st.filtered_last, 0.0),
            joint_ready=st.ready,
            joint_ids=self._ids,
            **out,
        )

    def _run_kernel(
        self, x: Sequence[np.ndarray], arrays: tuple[np.ndarray, ...] | None = None
    ) -> tuple[np.ndarray, ...]:
        """The conditions of cycles `count .. count+T-1` from `x` = [q, qd, tau, q_des],
        each `(T, n)` float64, through the kernel, advancing the stream, into `arrays`
        (zeroed `_kernel.outputs`, new if None)."""
        if self._impl is None:
            raise RuntimeError("the numpy path has no kernel")
        x = tuple(np.ascontiguousarray(s) for s in x)  # one compiled signature
        if arrays is None:
            arrays = _kernel.outputs(x[0].shape)
        k0, m = self._count, self._cfg.window
        prm, iprm = self._kprm
        sliding = self._cfg.update == "sliding"
        self._w = self._impl.run(
            self._hist, self._w, k0, self._stale, x, prm, iprm, sliding,
            self._kstf, self._ksti, self._kcmed, self._kcmad, self._kfresh, self._klastbad,
            self._kcsort, self._kcsend, self._kemed, self._kemad, self._kestart, self._kfwin,
            self._changes, self._kvmax, *arrays,
        )  # fmt: skip
        self._count += x[0].shape[0]
        if self._count > m:
            self._stale = False
        return arrays

    def run(
        self,
        q: object,
        qd: object,
        tau: object,
        q_des: object,
        *,
        momentum: object = None,
        beta: object = None,
    ) -> Series:
        """`step` over the rows of `(T, n)` arrays (units as `step`), continuing the stream:
        identical to calling `step` once per row, at the batch detector's one-thread
        speed with the kernel (a stream continues on one thread; `detect` of a whole
        recording uses every core). Feeding a long recording in pieces bounds the memory
        by the pieces'."""
        first = np.asarray(q)
        if first.ndim != 2:
            raise ValueError(f"q must have shape (T, {self._n}), got {first.shape}")
        shape = (first.shape[0], self._n)
        sig = [check_sample(nm, a, shape) for nm, a in (("q", q), ("qd", qd), ("tau", tau))]
        sig.append(check_sample("q_des", q_des, shape))
        k0, t_len, m = self._count, shape[0], self._cfg.window
        if self._impl is None or self._obs is not None:
            steps = [
                self.step(
                    *(s[r] for s in sig),
                    momentum=None if momentum is None else np.asarray(momentum)[r],
                    beta=None if beta is None else np.asarray(beta)[r],
                )
                for r in range(t_len)
            ]
            return _stack(steps, self._ids, shape)
        out = _kernel.unpack(self._run_chunks(sig))
        _with_residual(out, None, self._cfg.mode, False)
        return Series(ready=np.arange(k0, k0 + t_len) >= m, joint_ids=self._ids, **out)

    def _run_chunks(
        self, sig: Sequence[np.ndarray], arrays: tuple[np.ndarray, ...] | None = None
    ) -> tuple[np.ndarray, ...]:
        """`_run_kernel` over `(T, n)` signals, `CHUNK` rows at a time straight into
        the outputs (zeroed `_kernel.outputs`, new if None; the working memory beyond
        them: 4 · CHUNK · n floats, where a signal is not C-contiguous float64)."""
        t_len = sig[0].shape[0]
        if arrays is None:
            arrays = _kernel.outputs((t_len, self._n))
        for a in range(0, t_len, CHUNK):
            part = tuple(arr[a : a + CHUNK] for arr in arrays)  # views: written in place
            self._run_kernel([s[a : a + CHUNK] for s in sig], part)
        return arrays


#: Rows given to the kernel at once by `Detector.run` and the batch `detect`.
CHUNK = 4096


def _with_residual(
    out: dict[str, np.ndarray],
    res: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None,
    mode: str,
    ready: bool,
) -> None:
    """Add the residual's outputs `res` = (r, flag, fault, limit) to a cycle's conditions
    `out` and fuse the flags once `ready`."""
    if res is None:
        shape = out["collision"].shape
        out["residual"], out["residual_flag"] = np.zeros(shape), np.zeros(shape, dtype=bool)
        out["residual_limit"] = np.zeros(shape)
        return
    out["residual"], out["residual_flag"], out["residual_limit"] = res[0], res[1], res[3]
    out["fault"] = out["fault"] | res[2]
    if ready:
        out["collision"] = fuse_modes(out["collision"], res[1], mode) & ~out["fault"]


def _stack(steps: list[StepOutput], ids: np.ndarray, shape: tuple[int, int]) -> Series:
    """The `Series` of consecutive `StepOutput`s (shape (T, n), T may be 0)."""
    if not steps:
        return Series(ready=np.zeros(0, dtype=bool), joint_ids=ids, **empty_arrays(shape))
    names = [f for f in Series.__dataclass_fields__ if f not in ("ready", "joint_ids")]
    kw = {f: np.stack([getattr(o, f) for o in steps]) for f in names}
    return Series(ready=np.array([o.ready for o in steps]), joint_ids=ids, **kw)
