"""Properties of the detector over random signals and random settings."""

from dataclasses import fields

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from reference_detector import as_arrays, reference
from strategies import configs, signals

from detector import Detector, DetectorConfig, Series, detect

FIELDS = [f.name for f in fields(Series) if f.name not in ("ready", "joint_ids")]
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _stream(sig, cfg):
    q, qd, tau, q_des = sig
    det = Detector(cfg, n_joints=q.shape[1])
    return [det.step(q[k], qd[k], tau[k], q_des[k]) for k in range(len(q))]


@SETTINGS
@given(sig=signals(nonfinite=True), cfg=configs())
def test_step_equals_detect(sig, cfg):
    outs = _stream(sig, cfg)
    series = detect(*sig, cfg)
    assert [o.ready for o in outs] == series.ready.tolist()
    for name in FIELDS:
        np.testing.assert_array_equal(
            np.array([getattr(o, name) for o in outs]), getattr(series, name), err_msg=name
        )


@SETTINGS
@given(sig=signals(max_t=40, max_n=3, nonfinite=True), cfg=configs(max_window=8))
def test_matches_literal_reading_of_the_spec(sig, cfg):
    ready, col, conds, thr, fault = as_arrays(reference(*sig, cfg))
    s = detect(*sig, cfg)
    np.testing.assert_array_equal(s.ready, ready)
    np.testing.assert_array_equal(s.fault, fault)
    np.testing.assert_array_equal(s.conditions, conds)
    np.testing.assert_array_equal(s.collision, col)
    np.testing.assert_allclose(s.thresholds, thr, rtol=1e-9, atol=1e-12)


@SETTINGS
@given(cfg=configs(), t=st.integers(1, 80), n=st.integers(1, 5), seed=st.integers(0, 1000))
def test_constant_signals_never_flag(cfg, t, n, seed):
    levels = np.random.default_rng(seed).normal(0, 2, (4, n))
    sig = [np.broadcast_to(v, (t, n)).copy() for v in levels]
    sig[3] = sig[0].copy()  # tracking its target exactly
    s = detect(*sig, cfg)
    assert not s.collision.any()
    assert not s.conditions.any()


@SETTINGS
@given(sig=signals(), cfg=configs(), power=st.integers(-12, 12))
def test_torque_scale_leaves_condition_3_unchanged(sig, cfg, power):
    # A power of two scales every intermediate result exactly, so the claim
    # holds bit for bit (another factor only up to rounding at exact ties).
    cfg = cfg.replace(floor=(cfg.floor[0], cfg.floor[1], 0.0))
    q, qd, tau, q_des = sig
    a = detect(q, qd, tau, q_des, cfg)
    b = detect(q, qd, tau * 2.0**power, q_des, cfg)
    np.testing.assert_array_equal(a.conditions[..., 2], b.conditions[..., 2])
    np.testing.assert_array_equal(a.conditions[..., :2], b.conditions[..., :2])


@SETTINGS
@given(sig=signals(), cfg=configs(), extra=st.tuples(*[st.sampled_from([0.0, 1e-3, 0.1, 5.0])] * 3))
def test_raising_a_floor_never_adds_a_flag(sig, cfg, extra):
    higher = cfg.replace(floor=tuple(f + e for f, e in zip(cfg.floor, extra)))
    lo, hi = detect(*sig, cfg), detect(*sig, higher)
    assert not (hi.conditions & ~lo.conditions).any()
    assert not (hi.collision & ~lo.collision).any()


@SETTINGS
@given(sig=signals(), cfg=configs())
def test_fusions_are_nested(sig, cfg):
    res = {f: detect(*sig, cfg.replace(fusion=f)).collision for f in ("all", "majority", "any")}
    assert not (res["all"] & ~res["majority"]).any()
    assert not (res["majority"] & ~res["any"]).any()


def test_an_impact_is_flagged_by_all_three_conditions():
    rng = np.random.default_rng(3)
    t, n = 120, 3
    q = rng.normal(0, 1e-4, (t, n))
    qd = rng.normal(0, 1e-3, (t, n))
    tau = rng.normal(0, 0.01, (t, n))
    q_des = np.zeros((t, n))
    q[90:, 1] += 0.05  # the mallet pushes joint 1 off its target
    tau[90:, 1] += 3.0
    s = detect(q, qd, tau, q_des, DetectorConfig())
    assert s.collision[90, 1] and s.conditions[90, 1].all()
    assert not s.collision[:, [0, 2]].any()
    assert s[90].detected_ids == [1]
