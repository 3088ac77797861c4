"""The golden vectors of shared/golden/detector, reproduced by `step` and by `detect`."""

import json
from pathlib import Path

import numpy as np
import pytest

from detector import Detector, DetectorConfig, detect

GOLDEN = sorted((Path(__file__).parent / "data" / "golden").glob("*.npz"))
FLOATS = {"values": "values", "thresholds": "thresholds", "excess_torque": "excess_torque"}
EXACT = {"flags": "conditions", "final": "collision", "outliers": "outliers"}


def _load(path: Path):
    d = np.load(path)
    cfg = DetectorConfig.from_dict(json.loads(str(d["config"])))
    return d, cfg


def _check(name: str, got: dict, d) -> None:
    for gkey, key in FLOATS.items():
        np.testing.assert_allclose(
            got[key], d[gkey], rtol=1e-9, atol=1e-12, err_msg=f"{name}.{key}"
        )
    for gkey, key in EXACT.items():
        np.testing.assert_array_equal(got[key], d[gkey], err_msg=f"{name}.{key}")
    np.testing.assert_array_equal(got["ready"], d["ready"], err_msg=f"{name}.ready")


def test_golden_cases_present():
    assert len(GOLDEN) == 9
    # The cases must exercise something: impacts flagged and outliers replaced.
    assert all(np.load(p)["final"].any() for p in GOLDEN)
    assert any(np.load(p)["outliers"].any() for p in GOLDEN)


@pytest.mark.parametrize("path", GOLDEN, ids=[p.stem for p in GOLDEN])
def test_step_reproduces_golden(path):
    d, cfg = _load(path)
    det = Detector(cfg, n_joints=d["q"].shape[1])
    outs = [det.step(d["q"][k], d["qd"][k], d["tau"][k], d["q_des"][k]) for k in range(len(d["q"]))]
    keys = set(FLOATS.values()) | set(EXACT.values())
    got = {k: np.array([getattr(o, k) for o in outs]) for k in keys}
    got["ready"] = np.array([o.ready for o in outs])
    _check(path.stem, got, d)


@pytest.mark.parametrize("path", GOLDEN, ids=[p.stem for p in GOLDEN])
def test_detect_reproduces_golden(path):
    d, cfg = _load(path)
    s = detect(d["q"], d["qd"], d["tau"], d["q_des"], cfg)
    keys = set(FLOATS.values()) | set(EXACT.values()) | {"ready"}
    _check(path.stem, {k: getattr(s, k) for k in keys}, d)
