"""Live settings: what happens to the stored window when an operator tweaks it."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from detector import Detector, DetectorConfig, detect

FIELDS = ("collision", "conditions", "thresholds", "values", "outliers")


def _sig(t=300, n=3, seed=1):
    rng = np.random.default_rng(seed)
    q = rng.normal(0, 1e-3, (t, n)).cumsum(axis=0)
    tau = rng.normal(0, 0.05, (t, n))
    tau[rng.random((t, n)) < 0.03] += 4.0
    return [q, rng.normal(0, 1e-2, (t, n)), tau, q + rng.normal(0, 2e-4, (t, n))]


def _run(det, sig, ks):
    return [det.step(*(s[k] for s in sig)) for k in ks]


@settings(max_examples=40, deadline=None)
@given(
    k=st.integers(0, 150),
    update=st.sampled_from(["block", "sliding"]),
    change=st.sampled_from(
        [
            {"n_sigmas": 1.5},
            {"fill": "clip"},
            {"fusion": "any"},
            {"scale": (2.0, 0.5, 1.0)},
            {"floor": (0.0, 1e-3, 1.0)},
            {"hampel_window": 5},
            {"update": "sliding"},
            {"update": "block"},
        ]
    ),
)
def test_other_changes_apply_as_if_always_set(k, update, change):
    # Any change but the window: from the next cycle on, the detector answers as
    # one that had the new settings from the start (same stored samples).
    sig = _sig()
    old = DetectorConfig(update=update)
    new = old.replace(**change)
    det = Detector(old, n_joints=3)
    _run(det, sig, range(k))
    det.reconfigure(new)
    got = _run(det, sig, range(k, 300))
    want = detect(*sig, new)
    for name in FIELDS:
        np.testing.assert_array_equal(
            np.array([getattr(o, name) for o in got]), getattr(want, name)[k:], err_msg=name
        )


@pytest.mark.parametrize(("old_w", "new_w"), [(20, 30), (20, 10), (20, 45), (10, 20)])
@pytest.mark.parametrize("update", ["block", "sliding"])
def test_new_window_behaves_like_a_fresh_detector_fed_the_kept_samples(old_w, new_w, update):
    sig = _sig()
    k = 137
    det = Detector(DetectorConfig(window=old_w, update=update), n_joints=3)
    _run(det, sig, range(k))
    new = DetectorConfig(window=new_w, update=update)
    det.reconfigure(new)
    kept = min(k, 2 * old_w, 2 * new_w)
    assert det.samples_held == kept
    got = _run(det, sig, range(k, 300))
    want = detect(*(s[k - kept :] for s in sig), new)
    assert [o.ready for o in got] == want.ready[kept:].tolist()
    assert got[0].ready == (kept >= new_w)  # re-enters start-up only if it holds too few
    for name in FIELDS:
        np.testing.assert_array_equal(
            np.array([getattr(o, name) for o in got]), getattr(want, name)[kept:], err_msg=name
        )


def test_reconfigure_rejects_a_non_config():
    det = Detector(DetectorConfig(), n_joints=2)
    with pytest.raises(ValueError, match="DetectorConfig"):
        det.reconfigure({"window": 30})  # type: ignore[arg-type]
    assert det.cfg == DetectorConfig()
