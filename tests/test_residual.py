"""The momentum observer (detector/residual.py) and its detector modes, on constructed data."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from detector import Detector, DetectorConfig, detect
from detector.residual import RecentPeak, ResidualObserver, recent_peak, residual_series

DT = 0.008


def _stream(tau, p, beta, gain, median):
    obs = ResidualObserver(tau.shape[1], gain, median, DT)
    rs, vs = zip(*(obs.step(tau[k], p[k], beta[k]) for k in range(len(tau))))
    return np.array(rs), np.array(vs)


def _constant_push(n_cycles=400, n=3, t_on=200, ext=(2.0, -1.0, 0.0)):
    """A joint-space system driven by tau and an external torque from cycle `t_on`:
    p_k - p_{k-1} = (tau_k + ext_k - beta_k) dt exactly."""
    rng = np.random.default_rng(0)
    tau = rng.normal(0, 1, (n_cycles, n))
    beta = rng.normal(0, 1, (n_cycles, n))
    ext_arr = np.zeros((n_cycles, n))
    ext_arr[t_on:] = ext
    p = np.cumsum((tau + ext_arr - beta) * DT, axis=0)
    return tau, p, beta, ext_arr


def test_residual_estimates_the_external_torque():
    tau, p, beta, ext = _constant_push()
    r, valid = residual_series(tau, p, beta, gain=50.0, median=1, dt=DT)
    assert valid[1:].all()
    # Before the push: zero up to rounding; after 0.2 s (10 time constants): the push itself.
    assert np.abs(r[:200]).max() < 1e-9
    np.testing.assert_allclose(r[-1], ext[-1], atol=1e-3)
    # First-order response: 1 - exp(-K t) of the step after one cycle.
    assert r[200, 0] == pytest.approx(2.0 * (1 - math.exp(-50 * DT)), rel=1e-9)


def _ramp(n_cycles=400, n=3, t_on=200):
    """Smooth (monotone) torque and beta, a unit push from `t_on`: the median of any
    window is its centre sample."""
    k = np.arange(n_cycles)[:, None]
    tau = 0.01 * k * np.arange(1, n + 1)
    beta = 0.5 + 0.002 * k
    ext = (k >= t_on) * 1.0
    p = np.cumsum((tau + ext - beta) * DT, axis=0)
    return tau, p, beta


def test_median_removes_a_single_glitch_and_delays_by_half_the_window():
    tau, p, beta = _ramp()
    glitchy = tau.copy()
    glitchy[100, 1] += 30.0
    r1, _ = residual_series(glitchy, p, beta, 50.0, 1, DT)
    r3, _ = residual_series(glitchy, p, beta, 50.0, 3, DT)
    assert np.abs(r1[:200, 1]).max() > 5  # no median: the glitch reaches r
    assert np.abs(r3[:200]).max() < 0.05  # median 3: gone (the ramp's next sample stands in)
    # Two glitches in a row need a median of 5.
    glitchy[101, 1] += 30.0
    r3, _ = residual_series(glitchy, p, beta, 50.0, 3, DT)
    r5, _ = residual_series(glitchy, p, beta, 50.0, 5, DT)
    assert np.abs(r3[:200, 1]).max() > 5 and np.abs(r5[:200]).max() < 0.05
    # The residual at step k is the undelayed one of cycle k - (w - 1) / 2.
    r1, _ = residual_series(tau, p, beta, 50.0, 1, DT)
    r5, _ = residual_series(tau, p, beta, 50.0, 5, DT)
    np.testing.assert_allclose(r5[5:], r1[3:-2], atol=1e-9)
    assert r1[-1] == pytest.approx([1.0] * 3, abs=1e-6)


finite_or_not = st.one_of(
    st.floats(-50, 50, allow_nan=False, width=64), st.sampled_from([np.nan, np.inf, -np.inf])
)


@settings(max_examples=40, deadline=None)
@given(
    data=arrays(
        np.float64,
        st.tuples(st.integers(1, 30), st.just(6), st.integers(1, 3)),
        elements=finite_or_not,
    ),
    median=st.sampled_from([1, 3]),
    torque=st.sampled_from(["reading", "servo"]),
)
def test_gated_streaming_equals_batch_bit_for_bit(data, median, torque):
    tau, p, beta, q, qd, q_des = (data[:, i] for i in range(6))
    n = tau.shape[1]
    gate, kp, kv = np.full(n, 5.0), np.full(n, 2.0), np.full(n, 0.5)
    obs = ResidualObserver(n, 50.0, median, DT, gate, kp, kv, torque=torque)
    rs = np.array(
        [obs.step(tau[k], p[k], beta[k], q[k], qd[k], q_des[k])[0] for k in range(len(tau))]
    )
    rb, _ = residual_series(
        tau, p, beta, 50.0, median, DT, gate, kp, kv, None, q, qd, q_des, torque=torque
    )
    np.testing.assert_array_equal(rs, rb)
    assert np.isfinite(rb).all()
    assert np.isfinite(rb).all()


def test_servo_gate_removes_glitches_without_delay_but_not_a_pinned_servo():
    tau, p, beta = _ramp()
    n = tau.shape[1]
    # A servo law that explains the ramp exactly: kp (q_des - q) with q = 0, kv = 0.
    q, qd, q_des = np.zeros_like(tau), np.zeros_like(tau), tau / 100.0
    gate, kp, kv = np.full(n, 1.0), np.full(n, 100.0), np.zeros(n)
    args = (50.0, 1, DT, gate, kp, kv, None, q, qd, q_des)
    clean, _ = residual_series(tau, p, beta, *args)
    glitchy = tau.copy()
    glitchy[100, 1] += 30.0
    glitchy[150:152, 2] -= 20.0  # two in a row
    r, _ = residual_series(glitchy, p, beta, *args)
    np.testing.assert_allclose(r, clean, atol=1e-9)
    np.testing.assert_allclose(clean[250:], residual_series(tau, p, beta, 50.0, 1, DT)[0][250:])
    # Pinned at a torque limit: the reading leaves the law smoothly; it is kept, not replaced.
    pinned = tau.copy()
    pinned[300:, 0] = pinned[300, 0]
    r, _ = residual_series(pinned, p, beta, *args)
    ref, _ = residual_series(pinned, p, beta, 50.0, 1, DT)
    np.testing.assert_array_equal(r[:, 0], ref[:, 0])
    # With the servo's torque limit the law itself is pinned: a glitch on top is removed.
    limit = np.full(n, np.inf)
    limit[0] = abs(pinned[300, 0])
    pinned[350, 0] += 10.0
    lim_args = (50.0, 1, DT, gate, kp, kv, limit, q, qd, q_des)
    r, _ = residual_series(pinned, p, beta, *lim_args)
    ref_r, _ = residual_series(
        np.where(np.arange(400)[:, None] == 350, pinned - [10, 0, 0], pinned), p, beta, 50.0, 1, DT
    )
    np.testing.assert_allclose(r[:, 0], ref_r[:, 0], atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    data=arrays(
        np.float64,
        st.tuples(st.integers(1, 40), st.just(3), st.integers(1, 4)),
        elements=finite_or_not,
    ),
    gain=st.floats(1.0, 500.0),
    median=st.sampled_from([1, 3, 5]),
)
def test_streaming_equals_batch_bit_for_bit(data, gain, median):
    tau, p, beta = data[:, 0], data[:, 1], data[:, 2]
    rs, vs = _stream(tau, p, beta, gain, median)
    rb, vb = residual_series(tau, p, beta, gain, median, DT)
    np.testing.assert_array_equal(rs, rb)
    np.testing.assert_array_equal(vs, vb)
    assert np.isfinite(rb).all()  # the state never holds a NaN


def test_non_finite_input_holds_the_joint_and_does_not_poison_it():
    tau, p, beta, _ = _constant_push()
    bad = p.copy()
    bad[150, 0] = np.nan
    r, valid = residual_series(tau, bad, beta, 50.0, 3, DT)
    ref, _ = residual_series(tau, p, beta, 50.0, 3, DT)
    assert not valid[151, 0] and valid[151, 1:].all()  # centre of the step-151 window
    assert r[151, 0] == r[150, 0]  # held
    np.testing.assert_array_equal(r[:, 1:], ref[:, 1:])  # other joints untouched
    assert np.isfinite(r).all()
    # After the gap the joint tracks again: the push is estimated as without the gap.
    np.testing.assert_allclose(r[-1, 0], ref[-1, 0], atol=1e-6)


THR = (1.0, 1.0, 1.0)


def _signals(n_cycles=120, n=3):
    rng = np.random.default_rng(4)
    q = rng.normal(0, 1e-3, (n_cycles, n))
    return q, q * 0, rng.normal(0, 0.01, (n_cycles, n)), q.copy()


def test_residual_mode_flags_a_push_and_streaming_matches_detect():
    tau, p, beta, _ = _constant_push(n_cycles=120, t_on=80, ext=(3.0, 0.0, 0.0))
    q, qd, _, q_des = _signals()
    cfg = DetectorConfig(mode="residual", residual_threshold=THR, residual_median=3)
    det = Detector(cfg, n_joints=3)
    outs = [
        det.step(q[k], qd[k], tau[k], q_des[k], momentum=p[k], beta=beta[k]) for k in range(120)
    ]
    series = detect(q, qd, tau, q_des, cfg, momentum=p, beta=beta)
    for key in ("residual", "residual_flag", "collision", "fault"):
        np.testing.assert_array_equal(
            np.array([getattr(o, key) for o in outs]), getattr(series, key)
        )
    assert not series.collision[:81].any()
    assert series.collision[85:, 0].all() and not series.collision[:, 1:].any()
    # The margin is the knob: 4 x the threshold is never reached by a 3 N·m push.
    quiet = detect(q, qd, tau, q_des, cfg.replace(residual_margin=4.0), momentum=p, beta=beta)
    assert not quiet.collision.any()


def test_fusion_modes():
    tau, p, beta, _ = _constant_push(n_cycles=120, t_on=80, ext=(3.0, 0.0, 0.0))
    q, qd, _, q_des = _signals()
    base = DetectorConfig(residual_threshold=THR, fusion="any")
    cond = detect(q, qd, tau, q_des, base).collision
    res = detect(q, qd, tau, q_des, base.replace(mode="residual"), momentum=p, beta=beta)
    either = detect(q, qd, tau, q_des, base.replace(mode="either"), momentum=p, beta=beta)
    both = detect(q, qd, tau, q_des, base.replace(mode="both"), momentum=p, beta=beta)
    ready = res.ready[:, None]
    np.testing.assert_array_equal(either.collision, (cond | res.residual_flag) & ready)
    np.testing.assert_array_equal(both.collision, cond & res.residual_flag & ready)
    assert cond.any() and res.collision.any()


def test_conditions_mode_ignores_momentum_and_keeps_the_preset():
    q, qd, tau, q_des = _signals()
    plain = detect(q, qd, tau, q_des)
    with_terms = detect(q, qd, tau, q_des, momentum=np.full_like(q, np.nan), beta=q)
    for key in ("collision", "conditions", "values", "fault"):
        np.testing.assert_array_equal(getattr(plain, key), getattr(with_terms, key))
    assert not plain.residual.any() and not plain.residual_flag.any()


def test_residual_mode_needs_momentum_and_beta():
    cfg = DetectorConfig(mode="residual", residual_threshold=THR)
    det = Detector(cfg, n_joints=3)
    z = np.zeros(3)
    with pytest.raises(ValueError, match="momentum is required"):
        det.step(z, z, z, z)
    with pytest.raises(ValueError, match="beta must have shape"):
        det.step(z, z, z, z, momentum=z, beta=np.zeros(4))
    with pytest.raises(ValueError, match="momentum"):
        detect(np.zeros((5, 3)), *(np.zeros((5, 3)),) * 3, cfg)
    with pytest.raises(ValueError, match="3 entries but the detector has 4 joints"):
        Detector(cfg, n_joints=4)
    with pytest.raises(ValueError, match="3 entries but the detector has 4 joints"):
        Detector(DetectorConfig(), n_joints=4).reconfigure(cfg)


@pytest.mark.parametrize(
    "kw, needle",
    [
        ({"mode": "fused"}, "mode must be one of"),
        ({"mode": "residual"}, "residual_threshold is required"),
        ({"residual_gain": 0}, "residual_gain must be > 0"),
        ({"residual_gain": 1e5}, "residual_gain must be at most"),
        ({"residual_margin": -1}, "residual_margin must be > 0"),
        ({"residual_median": 4}, "residual_median must be an odd"),
        ({"residual_median": 11}, "residual_median must be an odd"),
        ({"residual_threshold": "1,2"}, "residual_threshold must be a list"),
        ({"residual_threshold": [1, -2]}, "residual_threshold must be > 0"),
        ({"residual_threshold": [1, float("nan")]}, "residual_threshold must be finite"),
        ({"residual_threshold": []}, "residual_threshold must have 1 to 1024"),
        ({"residual_gate": [1.0]}, "residual_gate needs residual_servo_kp"),
        (
            {"residual_gate": [1.0], "residual_servo_kp": [1, 2], "residual_servo_kv": [1]},
            "must have as many entries",
        ),
        ({"residual_servo_kp": ["x"]}, "residual_servo_kp must be a number"),
    ],
)
def test_config_validation_names_the_field(kw, needle):
    with pytest.raises(ValueError, match=needle):
        DetectorConfig(**kw)


def test_config_round_trips_and_live_reconfigure_keeps_the_observer():
    cfg = DetectorConfig(mode="either", residual_threshold=(0.5, 1.0, 2.0))
    assert DetectorConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.to_dict()["residual_threshold"] == [0.5, 1.0, 2.0]
    tau, p, beta, _ = _constant_push(n_cycles=120, t_on=60)
    q, qd, _, q_des = _signals()
    ref = Detector(cfg, n_joints=3)
    live = Detector(cfg.replace(residual_gain=20.0), n_joints=3)
    for k in range(120):
        if k == 30:
            live.reconfigure(cfg)  # the gain changes, the observer state is kept
        a = ref.step(q[k], qd[k], tau[k], q_des[k], momentum=p[k], beta=beta[k])
        b = live.step(q[k], qd[k], tau[k], q_des[k], momentum=p[k], beta=beta[k])
    assert np.isfinite(b.residual).all()
    np.testing.assert_allclose(a.residual, b.residual, atol=1e-3)  # converged to the same push


# --- the adaptive limit (residual_adaptive) -------------------------------------------


def _quiet_then_push(n_cycles=300, n=3, t_on=200, ext=(1.0, 0.0, 0.0), seed=1):
    """A quiet residual (noise ~0.01 N·m) and a push of `ext` N·m from cycle `t_on`."""
    rng = np.random.default_rng(seed)
    tau = rng.normal(0, 0.01, (n_cycles, n))
    beta = np.zeros((n_cycles, n))
    ext_arr = np.zeros((n_cycles, n))
    ext_arr[t_on:] = ext
    p = np.cumsum((tau + ext_arr - beta) * DT, axis=0)
    q = np.zeros((n_cycles, n))
    return (q, q.copy(), tau, q.copy()), p, beta


ADAPT = DetectorConfig(
    mode="residual",
    residual_threshold=(5.0, 5.0, 5.0),
    residual_median=3,
    residual_adaptive=3.0,
    residual_adaptive_window=0.25,  # 31 cycles
    residual_adaptive_floor=0.1,
)


def _first_flag(series, joint=0):
    rows = np.flatnonzero(series.residual_flag[:, joint])
    return int(rows[0]) if len(rows) else None


def test_adaptive_limit_flags_a_push_far_below_the_static_threshold():
    sig, p, beta = _quiet_then_push()
    static = detect(*sig, ADAPT.replace(residual_adaptive=0.0), momentum=p, beta=beta)
    adaptive = detect(*sig, ADAPT, momentum=p, beta=beta)
    assert not static.residual_flag.any()  # 1 N·m never reaches 5
    first = _first_flag(adaptive)
    assert first is not None and 200 <= first <= 204
    assert not adaptive.residual_flag[:200].any() and not adaptive.residual_flag[:, 1:].any()
    # Once the push has been there for the window, it is the recent level: the flag ends.
    assert not adaptive.residual_flag[200 + 60 :].any()
    # The limit is reported: static (margin · 5 N·m) until the history exists, then lowered
    # to c · the recent peak (at least the floor), and the flag is |r| over it.
    np.testing.assert_array_equal(static.residual_limit, 5.0)
    lim = adaptive.residual_limit
    assert (lim[:31] == 5.0).all() and (lim[60:200] < 1.0).all() and (lim >= 0.1).all()
    np.testing.assert_array_equal(adaptive.residual_flag, np.abs(adaptive.residual) > lim)


def test_adaptive_limit_is_never_above_the_static_one_and_waits_for_its_history():
    # A push at cycle 10, before 25 outputs exist: only the static threshold applies.
    sig, p, beta = _quiet_then_push(t_on=10, ext=(6.0, 1.0, 0.0))
    adaptive = detect(*sig, ADAPT, momentum=p, beta=beta)
    static = detect(*sig, ADAPT.replace(residual_adaptive=0.0), momentum=p, beta=beta)
    np.testing.assert_array_equal(adaptive.residual_flag[:, 1], False)  # 1 N·m early: no flag
    # Where the static threshold flags, the adaptive one does too (min of the two).
    assert (adaptive.residual_flag | ~static.residual_flag).all()


def test_adaptive_limit_stays_static_in_a_grace():
    sig, p, beta = _quiet_then_push()
    graced = ADAPT.replace(grace=0.1)  # 12 cycles after each commanded change

    def first_flag_with_step_at(k0):
        q_des = sig[3].copy()
        q_des[k0:, 2] += 1e-3  # a step in joint 2's command: changes at k0 .. k0 + 2
        return _first_flag(detect(sig[0], sig[1], sig[2], q_des, graced, momentum=p, beta=beta))

    # Joint 2's commanded change puts every joint's adaptive limit off: a push arriving in
    # the grace meets the static threshold only (and is the recent level once it ends).
    assert first_flag_with_step_at(195) is None
    # A grace that ended before the push changes nothing.
    assert 200 <= first_flag_with_step_at(170) <= 204


@pytest.mark.parametrize("kernel_choice", ["numpy", "auto"])
@pytest.mark.parametrize("grace, guard", [(0.0, 0.0), (0.1, 0.0), (0.1, 0.024)])
def test_adaptive_streaming_equals_batch_bit_for_bit(kernel_choice, grace, guard):
    from detector import _kernel

    before = _kernel.name()
    _kernel.use(kernel_choice)
    try:
        sig, p, beta = _quiet_then_push(ext=(1.0, 0.4, 0.0), seed=3)
        p = p + np.r_[np.zeros(260), -0.5 * DT * np.arange(1, 41)][:, None] * [0, 0, 1]
        q_des = sig[3].copy()
        q_des[198:, 1] += 1e-3  # a commanded change as the push comes
        q_des[230:, 0] -= 2e-3
        glitch = np.where(np.arange(300) % 37 == 5, 3.0, 0.0)[:, None]
        sig = (sig[0], sig[1], sig[2] + glitch, q_des)
        cfg = ADAPT.replace(
            grace=grace,
            residual_adaptive=2.0,
            residual_adaptive_floor=0.05,
            residual_adaptive_guard=guard,
        )
        series = detect(*sig, cfg, momentum=p, beta=beta)
        det = Detector(cfg, n_joints=3)
        outs = [det.step(*(s[k] for s in sig), momentum=p[k], beta=beta[k]) for k in range(300)]
        for key in ("residual", "residual_flag", "collision"):
            np.testing.assert_array_equal(
                np.array([getattr(o, key) for o in outs]), getattr(series, key), err_msg=key
            )
        # The case exercises the limit: it flags where the static threshold does not.
        static = detect(*sig, cfg.replace(residual_adaptive=0.0), momentum=p, beta=beta)
        assert series.residual_flag.sum() > static.residual_flag.sum()
    finally:
        _kernel.use(before)


def _rising(n_cycles=300, t_on=200, factor=2.0, top=2.0):
    """`(sig, p, beta)` of 3 joints whose residual is quiet (~0.01 N·m), then on joint 0
    rises `factor`-fold each cycle from 0.02 N·m at `t_on` up to `top` N·m (gain 6000: the
    residual is the external torque of the cycle)."""
    sig, p, beta = _quiet_then_push(n_cycles, t_on=t_on, ext=(0.0, 0.0, 0.0))
    ext = np.zeros(n_cycles)
    ext[t_on:] = np.minimum(0.02 * factor ** np.arange(n_cycles - t_on), top)
    p = p + np.cumsum(ext * DT)[:, None] * [1.0, 0.0, 0.0]
    return sig, p, beta


def test_recent_peak_leaves_out_the_guard():
    r = np.arange(1.0, 21.0)[:, None] * [1.0, -1.0]  # |r| = 1 .. 20, cycles 0 .. 19
    np.testing.assert_array_equal(recent_peak(r, 4)[4:, 0], np.arange(4.0, 20.0))
    guarded = recent_peak(r, 4, guard=3)
    assert np.isnan(guarded[:7]).all()
    np.testing.assert_array_equal(guarded[7:], np.arange(4.0, 17.0)[:, None] * [1, 1])
    stream = RecentPeak(2, 4, guard=3)
    for k in range(20):
        got = stream.peak()
        if k < 7:
            assert got is None
        else:
            np.testing.assert_array_equal(got, guarded[k])
        stream.push(r[k])


@pytest.mark.parametrize(
    "guard, cycles", [(0.0, 0), (0.004, 1), (0.012, 2), (0.02, 3), (0.04, 5), (0.1, 13)]
)
def test_the_guard_is_whole_cycles_to_the_nearest_and_at_least_one(guard, cycles):
    assert DetectorConfig(residual_adaptive_guard=guard).adaptive_guard_cycles == cycles


def test_adaptive_guard_keeps_a_rising_impact_from_lifting_its_own_limit():
    # A load doubling each cycle: without a guard each cycle's limit is 3 × the one before,
    # so it never flags below the static threshold (5 N·m); with a guard of 3 cycles the
    # limit is still the quiet residual's when the load passes 3 × it.
    sig, p, beta = _rising()
    cfg = ADAPT.replace(residual_median=1, residual_gain=6000.0)
    plain = detect(*sig, cfg, momentum=p, beta=beta)
    guarded = detect(*sig, cfg.replace(residual_adaptive_guard=3 * DT), momentum=p, beta=beta)
    assert not plain.residual_flag.any()
    first = _first_flag(guarded)
    assert first is not None and 200 <= first <= 204
    assert not guarded.residual_flag[:, 1:].any()
    assert guarded.residual_limit[first, 0] < 0.2 < plain.residual_limit[first, 0]


def test_adaptive_history_restarts_when_its_length_changes():
    def first_flag(t_on):
        sig, p, beta = _quiet_then_push(t_on=t_on)
        det = Detector(ADAPT.replace(residual_adaptive_window=1.0), n_joints=3)  # 125 cycles
        flags = []
        for k in range(300):
            if k == 190:  # 31 cycles of history from here on: the limit applies from 221
                det.reconfigure(ADAPT)
            out = det.step(*(s[k] for s in sig), momentum=p[k], beta=beta[k])
            flags.append(out.residual_flag[0])
        rows = np.flatnonzero(flags)
        return int(rows[0]) if len(rows) else None

    assert first_flag(205) is None
    assert 230 <= first_flag(230) <= 234


@pytest.mark.parametrize(
    "kw, needle",
    [
        ({"residual_adaptive": 0.5}, "residual_adaptive must be 0 \\(off\\) or from 1 to 100"),
        ({"residual_adaptive": -1}, "residual_adaptive must be >= 0"),
        ({"residual_adaptive_window": 0.2}, "residual_adaptive_window must be from 0.25 to 2"),
        ({"residual_adaptive_window": 5.0}, "residual_adaptive_window must be from 0.25 to 2"),
        ({"residual_adaptive": 100.0001}, "got 100.0001"),  # the value as given, not rounded
        ({"residual_adaptive_floor": 0.0}, "residual_adaptive_floor must be > 0"),
        ({"residual_adaptive_floor": 1e9}, "residual_adaptive_floor must be at most"),
        ({"residual_adaptive_guard": -0.01}, "residual_adaptive_guard must be from 0 to 0.1 s"),
        ({"residual_adaptive_guard": 0.2}, "residual_adaptive_guard must be from 0 to 0.1 s"),
    ],
)
def test_adaptive_options_are_validated(kw, needle):
    with pytest.raises(ValueError, match=needle):
        DetectorConfig(**kw)


def test_servo_torque_integrates_the_law_not_the_quantised_reading():
    tau, p, beta = _ramp()
    n = tau.shape[1]
    q, qd, q_des = np.zeros_like(tau), np.zeros_like(tau), tau / 100.0
    gate, kp, kv = np.full(n, 1.0), np.full(n, 100.0), np.zeros(n)
    # A current sensor with a coarse quantum: the law (the same torque from the encoders)
    # carries none of its rounding error.
    coarse = np.round(tau / 0.077) * 0.077
    law_args = (50.0, 1, DT, gate, kp, kv, None, q, qd, q_des)
    r_read, _ = residual_series(coarse, p, beta, *law_args)
    r_law, _ = residual_series(coarse, p, beta, *law_args, torque="servo")
    exact, _ = residual_series(tau, p, beta, 50.0, 1, DT)
    np.testing.assert_allclose(r_law, exact, atol=1e-9)
    assert np.abs(r_read - exact)[50:].max() > 0.01  # the reading's rounding is in r
    # The push (from cycle 200) is the residual's, whatever the torque it integrates.
    assert r_law[260:].min() > 0.9
    # Pinned at a limit the law does not know: the reading departs slowly, the gate lets
    # it through, and servo mode takes it (the law is wrong there, the reading is not).
    pinned = tau.copy()
    pinned[200:, 0] = pinned[200, 0]
    r, _ = residual_series(pinned, p, beta, *law_args, torque="servo")
    ref, _ = residual_series(pinned, p, beta, 50.0, 1, DT)
    far = np.abs(pinned[:, 0] - tau[:, 0]) > 1.0
    assert far.any()
    np.testing.assert_allclose(r[-1, 0], ref[-1, 0], atol=0.05)
    # A glitch is neither the law's nor passed through: removed, as by the gate.
    glitchy = tau.copy()
    glitchy[100, 1] += 30.0
    r, _ = residual_series(glitchy, p, beta, *law_args, torque="servo")
    np.testing.assert_allclose(r, exact, atol=1e-9)


def test_servo_torque_needs_the_fitted_law_and_names_its_options():
    thr = (1.0, 1.0)
    with pytest.raises(ValueError, match="residual_torque='servo' needs residual_gate"):
        DetectorConfig(mode="residual", residual_threshold=thr, residual_torque="servo")
    with pytest.raises(ValueError, match=r"residual_torque must be one of \('reading', 'servo'\)"):
        DetectorConfig(mode="residual", residual_threshold=thr, residual_torque="law")
    cfg = DetectorConfig(
        mode="residual",
        residual_threshold=thr,
        residual_torque="servo",
        residual_gate=(1.0, 1.0),
        residual_servo_kp=(10.0, 10.0),
        residual_servo_kv=(1.0, 1.0),
    )
    assert DetectorConfig.from_dict(cfg.to_dict()) == cfg
