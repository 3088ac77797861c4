"""Bad input: clear ValueErrors for misuse; non-finite samples never crash or flag."""

import numpy as np
import pytest

from detector import Detector, DetectorConfig, detect, hampel_filter


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"window": 2}, "window"),
        ({"window": 10.5}, "window"),
        ({"window": "20"}, "window"),
        ({"hampel_window": 8}, "hampel_window"),
        ({"hampel_window": 21}, "hampel_window"),
        ({"dt": 0}, "dt"),
        ({"dt": -0.008}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"n_sigmas": -1}, "n_sigmas"),
        ({"fill": "nearest"}, "fill"),
        ({"update": "rolling"}, "update"),
        ({"fusion": "two"}, "fusion"),
        ({"scale": (1, 1)}, "scale"),
        ({"scale": (1, -1, 1)}, "scale"),
        ({"floor": "abc"}, "floor"),
        ({"floor": (0, 0, float("inf"))}, "floor"),
        # Settings that would switch a condition off without a word.
        ({"floor": (1e300, 0, 0)}, r"floor\[0\] must be at most 10,"),
        ({"floor": (0, 0, 1e7)}, r"floor\[2\].*switches condition C3 off"),
        ({"scale": (1, 1e3, 1)}, r"scale\[1\] must be at most 100"),
        ({"n_sigmas": 1e300}, "n_sigmas must be at most 100"),
        ({"windw": 20}, "windw"),
    ],
)
def test_invalid_config_names_the_field(changes, field):
    with pytest.raises(ValueError, match=field):
        DetectorConfig().replace(**changes)


def test_paper_preset():
    cfg = DetectorConfig()
    assert (cfg.dt, cfg.window, cfg.hampel_window, cfg.n_sigmas) == (0.008, 20, 9, 3.0)
    assert (cfg.fill, cfg.update, cfg.fusion) == ("linear", "block", "all")
    assert cfg.scale == (1.0, 1.0, 1.0) and cfg.floor == (0.0, 0.0, 0.0)
    assert DetectorConfig.from_dict(cfg.to_dict()) == cfg


@pytest.mark.parametrize(
    ("arg", "value", "match"),
    [
        ("q", np.zeros(4), r"q must have shape \(3,\)"),
        ("qd", np.zeros((3, 1)), r"qd must have shape"),
        ("tau", np.array(["a", "b", "c"]), "tau must be a real numeric array"),
        ("q_des", np.zeros(3, dtype=complex), "q_des must be a real numeric array"),
        ("q", np.array([True, False, True]), "q must be a real numeric array"),
        ("tau", [None, 1.0, 2.0], "tau must be a real numeric array"),
    ],
)
def test_step_rejects_bad_samples(arg, value, match):
    det = Detector(DetectorConfig(window=3, hampel_window=3), n_joints=3)
    kw = {k: np.zeros(3) for k in ("q", "qd", "tau", "q_des")}
    kw[arg] = value
    with pytest.raises(ValueError, match=match):
        det.step(**kw)
    # The failed call stored nothing: the next good sample is the first one.
    kw[arg] = np.zeros(3)
    det.step(**kw)
    assert det.samples_held == 1


def test_detect_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="tau must have shape"):
        detect(np.zeros((10, 2)), np.zeros((10, 2)), np.zeros((10, 3)), np.zeros((10, 2)))
    with pytest.raises(ValueError, match=r"q must have shape \(T, n\)"):
        detect(np.zeros(10), np.zeros(10), np.zeros(10), np.zeros(10))


def test_constructor_checks():
    with pytest.raises(ValueError, match="n_joints"):
        Detector(DetectorConfig(), n_joints=0)
    with pytest.raises(ValueError, match="joint_ids"):
        Detector(DetectorConfig(), n_joints=2, joint_ids=[1, 1])
    with pytest.raises(ValueError, match="cfg"):
        Detector({"window": 20}, n_joints=2)  # type: ignore[arg-type]


def _signals(t=200, n=4, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.normal(0, 1e-3, (t, n)).cumsum(axis=0)
    qd = rng.normal(0, 1e-2, (t, n))
    tau = rng.normal(0, 0.05, (t, n))
    q_des = q + rng.normal(0, 1e-4, (t, n))
    if t > 150:
        tau[150, :] += 5.0
        q[150:, :] += 0.02
    return [q, qd, tau, q_des]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("update", ["block", "sliding"])
def test_nonfinite_samples_set_fault_and_spare_other_joints(bad, update):
    cfg = DetectorConfig(update=update)
    sig = _signals()
    clean = detect(*sig, cfg)
    dirty_sig = [s.copy() for s in sig]
    dirty_sig[2][[30, 60, 61, 100, 150], 0] = bad  # joint 0's torque glitches, incl. at the impact
    dirty_sig[0][70, 0] = bad
    det = Detector(cfg, n_joints=4)
    outs = [det.step(*(s[k] for s in dirty_sig)) for k in range(200)]
    fault = np.array([o.fault for o in outs])
    flags = np.array([o.collision for o in outs])
    assert fault[[30, 60, 61, 70, 100, 150], 0].all()
    assert fault.sum() == 6
    assert not flags[[30, 60, 61, 70, 100, 150], 0].any()
    for o in outs:  # every float output stays finite
        for name in ("values", "thresholds", "excess_torque", "ranges", "readings"):
            assert np.isfinite(getattr(o, name)).all(), name
    # Joints 1..3 are untouched by joint 0's trouble.
    np.testing.assert_array_equal(flags[:, 1:], clean.collision[:, 1:])
    np.testing.assert_array_equal(
        np.array([o.thresholds for o in outs])[:, 1:], clean.thresholds[:, 1:]
    )
    assert clean.collision[150].all()  # the impact is there to be missed


def test_joint_with_too_few_finite_samples_is_not_ready():
    sig = _signals(t=60, n=2)
    sig[1][:, 0] = np.nan  # joint 0 never reports a velocity
    s = detect(*sig, DetectorConfig(update="sliding"))
    assert s.ready[20:].all()
    assert not s.joint_ready[:, 0].any() and s.joint_ready[20:, 1].all()
    assert not s.collision[:, 0].any() and s.fault[:, 0].all()


def test_hampel_filter_replaces_a_glitch():
    x = np.array([0.0, 0.1, -0.1, 0.05, 9.0, 0.0, 0.1, -0.05, 0.0])
    lin = hampel_filter(x, window=5, fill="linear")
    assert lin.outliers.tolist() == [False] * 4 + [True] + [False] * 4
    assert lin.filtered[4] == pytest.approx(0.025)  # halfway between its neighbours
    clip = hampel_filter(x, window=5, fill="clip")
    assert clip.filtered[4] == pytest.approx(clip.median[4] + 3 * clip.mad[4])
    rows = hampel_filter(np.stack([x, x[::-1]]), window=5)
    np.testing.assert_array_equal(rows.filtered[1], lin.filtered[::-1])
    cols = hampel_filter(np.stack([x, x]).T, window=5, axis=0)
    np.testing.assert_array_equal(cols.filtered[:, 0], lin.filtered)
    with pytest.raises(ValueError, match="window"):
        hampel_filter(x, window=4)
