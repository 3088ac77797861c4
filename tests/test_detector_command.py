"""The command-aware options of the conditions (spec §9): step == detect, validation,
and what each option does on constructed signals."""

from dataclasses import fields

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from strategies import configs, signals

from detector import Detector, DetectorConfig, Series, _kernel, detect
from detector.command import grace_series, grace_step

FIELDS = [f.name for f in fields(Series) if f.name not in ("ready", "joint_ids")]
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def command_configs(draw):
    cfg = draw(configs())
    beyond = 3 * cfg.window * cfg.dt  # past the 2·window samples held
    return cfg.replace(
        condition1=draw(st.sampled_from(["position", "tracking"])),
        grace=draw(st.sampled_from([0.0, cfg.dt, 3 * cfg.dt, beyond])),
        grace_jerk=draw(st.sampled_from([0.5, 3.0, 1e6])),
        grace_trigger=draw(st.sampled_from(["jerk", "jerk+start"])),
        grace_scale=draw(st.sampled_from([1.0, 2.0, 1e3])),
    )


@st.composite
def commanded(draw, max_t=80, max_n=4):
    """(q, qd, tau, q_des): a command of piecewise-constant acceleration (occasional
    commanded changes), the joint lagging it with noise, occasional impacts and NaN."""
    t = draw(st.integers(1, max_t))
    n = draw(st.integers(1, max_n))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    acc = np.zeros((t, n))
    for j in range(n):
        for k in rng.choice(t, size=min(t, 3), replace=False):
            acc[k:, j] = rng.normal(0, 6)
    q_des = np.cumsum(np.cumsum(acc, axis=0) * 0.008, axis=0) * 0.008
    q = np.round((q_des + rng.normal(0, 2e-5, (t, n))) / 1.25e-5) * 1.25e-5
    tau = np.round(rng.normal(0, 0.05, (t, n)) / 0.016) * 0.016
    hit = rng.random((t, n)) < 0.03
    q[hit] += 0.01
    tau[hit] += 3.0
    qd = np.gradient(q, axis=0) / 0.008 if t > 1 else np.zeros((t, n))
    sig = np.stack([q, qd, tau, q_des])
    if draw(st.booleans()):
        sig[rng.random(sig.shape) < 0.05] = np.nan
    return tuple(sig)


def _assert_step_equals_detect(sig, cfg):
    q, qd, tau, q_des = sig
    det = Detector(cfg, n_joints=q.shape[1])
    outs = [det.step(q[k], qd[k], tau[k], q_des[k]) for k in range(len(q))]
    series = detect(*sig, cfg)
    assert [o.ready for o in outs] == series.ready.tolist()
    for name in FIELDS:
        np.testing.assert_array_equal(
            np.array([getattr(o, name) for o in outs]), getattr(series, name), err_msg=name
        )


@SETTINGS
@given(sig=signals(nonfinite=True), cfg=command_configs())
def test_step_equals_detect_on_random_signals(sig, cfg):
    _assert_step_equals_detect(sig, cfg)


@SETTINGS
@given(sig=commanded(), cfg=command_configs())
def test_step_equals_detect_on_commanded_motion(sig, cfg):
    _assert_step_equals_detect(sig, cfg)


@SETTINGS
@given(sig=commanded(), cfg=command_configs())
def test_grace_only_removes_flags(sig, cfg):
    without = detect(*sig, cfg.replace(grace=0.0))
    with_ = detect(*sig, cfg)
    assert not (with_.collision & ~without.collision).any()
    if cfg.grace_scale == 1.0:  # the own-joint grace leaves the condition bits alone
        np.testing.assert_array_equal(with_.conditions, without.conditions)


def test_paper_preset_is_unchanged():
    cfg = DetectorConfig()
    assert (cfg.condition1, cfg.grace, cfg.grace_scale) == ("position", 0.0, 1.0)
    assert cfg == DetectorConfig.from_dict(cfg.to_dict())


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"condition1": "velocity"}, "condition1"),
        ({"grace": -0.1}, "grace"),
        ({"grace": 2.5}, "grace"),  # > MAX_GRACE
        ({"grace": "0.1"}, "grace"),
        ({"grace_jerk": 0.0}, "grace_jerk"),
        ({"grace_jerk": float("nan")}, "grace_jerk"),
        ({"grace_scale": 0.5}, "grace_scale"),
        ({"grace_trigger": "start"}, "grace_trigger"),
    ],
)
def test_bad_options_name_the_field(change, field):
    with pytest.raises(ValueError, match=field):
        DetectorConfig().replace(**change)


def _ramp(t_len=200, n=2, start=100, acc=6.0):
    """Joint 0 commanded from rest at `acc` rad/s² from cycle `start` and tracking it
    exactly; joint 1 at rest."""
    # Integrated as the command smoother does: v += a·dt, then q += v·dt.
    v = np.clip(np.arange(t_len) - start, 0, None) * acc * 0.008
    q_des = np.zeros((t_len, n))
    q_des[:, 0] = np.cumsum(v * 0.008)
    q = q_des.copy()
    return q, np.zeros_like(q), np.zeros_like(q), q_des


def test_tracking_condition_ignores_a_commanded_acceleration():
    q, qd, tau, q_des = _ramp()
    pos = detect(q, qd, tau, q_des, DetectorConfig(fusion="any", update="sliding"))
    trk = detect(
        q, qd, tau, q_des, DetectorConfig(fusion="any", update="sliding", condition1="tracking")
    )
    assert pos.conditions[100:, 0, 0].any()  # |ΔPc| grows past the window's max
    assert not trk.conditions[:, :, 0].any()  # Δ(Pc − Pd) stays 0


def test_grace_follows_a_commanded_change_for_its_duration():
    q_des = _ramp(start=100)[3]
    cfg = DetectorConfig(grace=0.04, grace_jerk=3.0, grace_scale=2.0)  # 5 cycles
    own, boost = grace_series(q_des, cfg)
    # The acceleration jumps 0 → 6 rad/s² at cycle 101 (the first cycle with Pd > 0).
    assert own[:, 0].tolist() == [101 <= k <= 105 for k in range(200)]
    assert not own[:, 1].any()
    assert (boost[101:106] == 2.0).all() and (boost[:101] == 1.0).all()
    assert (boost[106:] == 1.0).all()
    # The streaming form at one cycle sees the same.
    g = 5
    for k in (100, 101, 105, 106):
        o, b = grace_step(q_des[k - g - 2 : k + 1].T, cfg)
        assert o.tolist() == own[k].tolist() and b.tolist() == boost[k].tolist()


def test_a_start_from_rest_is_a_commanded_change_with_jerk_start():
    # Joint 0 fades in from rest as a scripted motion does (jerk 0.02 rad/s², far under
    # any grace_jerk); joint 1 moves all along (a sine, never at rest); joint 2 rests.
    t_len, start = 200, 100
    k = np.arange(t_len)
    q_des = np.zeros((t_len, 3))
    q_des[start:, 0] = 0.5 * 0.02 * ((k[start:] - start) * 0.008) ** 3 / 3
    q_des[:, 1] = 0.1 * np.sin(2 * np.pi * k * 0.008 / 4.0)
    cfg = DetectorConfig(grace=0.04, grace_jerk=1.0)  # 5 cycles
    assert not grace_series(q_des, cfg)[0].any()
    own, _ = grace_series(q_des, cfg.replace(grace_trigger="jerk+start"))
    # Pd first differs from the cycle before at start + 1: a grace of 5 cycles from there.
    assert own[:, 0].tolist() == [start + 1 <= c <= start + 5 for c in range(t_len)]
    assert not own[:, 1:].any()
    # A hit on the joint just after it starts moving is graced; the stream agrees.
    q = q_des.copy()
    q[start + 3 :, 0] += 0.01
    sig = (q, np.zeros_like(q), np.zeros_like(q), q_des)
    base = DetectorConfig(fusion="any", update="sliding", condition1="tracking", grace=0.04)
    plain = detect(*sig, base)
    graced = detect(*sig, base.replace(grace_trigger="jerk+start"))
    assert plain.collision[start + 3, 0] and not graced.collision[start + 3, 0]
    _assert_step_equals_detect(sig, base.replace(grace_trigger="jerk+start"))


def test_grace_silences_the_joint_whose_command_jumped():
    # Joint 0 is held abruptly (its command stops dead) and overshoots, as a servo does:
    # without a grace that looks like an impact.
    t_len = 200
    q_des = np.zeros((t_len, 1))
    q_des[:100, 0] = np.arange(100) * 0.008 * 1.5  # 1.5 rad/s, then held
    q_des[100:, 0] = q_des[99, 0]
    q = q_des.copy()
    q[100:110, 0] += 0.03 * np.exp(-np.arange(10) / 3.0)  # the overshoot
    rng = np.random.default_rng(0)
    tau = rng.normal(0, 0.05, (t_len, 1))
    tau[100:103, 0] += [5.0, -4.0, 3.0]
    sig = (q, np.zeros_like(q), tau, q_des)
    base = DetectorConfig(update="sliding", fusion="all")
    assert detect(*sig, base).collision[100:110].any()
    assert not detect(*sig, base.replace(grace=0.15)).collision.any()


def _noisy_ramp(k0: int, t_len: int = 200, n: int = 2, seed: int = 3):
    """Signals at rest until joint 0's command starts a ramp at cycle `k0` (commanded
    changes at `k0` and `k0 + 1`), then runs on; noise on the readings."""
    rng = np.random.default_rng(seed)
    q_des = np.zeros((t_len, n))
    q_des[k0:, 0] = 0.01 * np.arange(1, t_len - k0 + 1)
    q = q_des + rng.normal(0, 1e-4, (t_len, n))
    qd = rng.normal(0, 1e-2, (t_len, n))
    tau = rng.normal(0, 0.05, (t_len, n))
    return q, qd, tau, q_des


@pytest.mark.parametrize("impl", ["numpy", "numba"])
def test_a_grace_reaches_past_the_samples_held(impl):
    """A grace of 40 cycles with a window of 5 (10 samples held): the commanded change is
    remembered, not read back from the samples, in the stream and in batch; every joint's
    thresholds are doubled from the change until 40 cycles after the last one."""
    if impl == "numba":
        pytest.importorskip("numba")
    sig = _noisy_ramp(100)
    cfg = DetectorConfig(window=5, hampel_window=3, grace=40 * 0.008, grace_scale=2.0)
    plain = detect(*sig, cfg.replace(grace_scale=1.0))
    before = _kernel.name()
    _kernel.use(impl)
    try:
        runs = [detect(*sig, cfg), Detector(cfg, n_joints=2).run(*sig)]
    finally:
        _kernel.use(before)  # type: ignore[arg-type]
    k = np.arange(200)
    expect = np.where((k >= 100) & (k <= 101 + 39), 2.0, 1.0)
    for got in runs:
        ready = plain.thresholds[:, 0, 0] > 0
        ratio = got.thresholds[ready, 0, 0] / plain.thresholds[ready, 0, 0]
        np.testing.assert_array_equal(ratio, expect[ready])
        assert not got.collision[100:141, 0].any()  # the ramp's own joint, in its grace


@pytest.mark.parametrize(
    "change",
    [{"grace_jerk": 1e6}, {"grace": 0.08}, {"window": 7}, {"grace": 0.0}, {"hampel_window": 5}],
    ids=lambda c: ",".join(f"{k}={v}" for k, v in c.items()),
)
@pytest.mark.parametrize("cut", [104, 130])  # the changes held, or no longer held
def test_after_a_reconfigure_both_paths_judge_the_changes_held_alike(change, cut):
    """A live change of settings re-judges the commanded changes among the samples held
    (older ones are forgotten), identically on the numpy path and the kernel."""
    pytest.importorskip("numba")
    sig = _noisy_ramp(100)
    cfg = DetectorConfig(window=5, hampel_window=3, grace=40 * 0.008, grace_scale=2.0)
    runs = []
    for impl in ("numpy", "numba"):
        before = _kernel.name()
        _kernel.use(impl)  # type: ignore[arg-type]
        try:
            det = Detector(cfg, n_joints=2)
            a = det.run(*(s[:cut] for s in sig))
            det.reconfigure(cfg.replace(**change))
            runs.append((a, det.run(*(s[cut:] for s in sig))))
        finally:
            _kernel.use(before)  # type: ignore[arg-type]
    for ref, got in zip(runs[0], runs[1], strict=True):
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), err_msg=name)
