"""End to end: the simulated robot's signals through the paper's detector."""

import numpy as np
import pytest

from detector import Detector, DetectorConfig
from sim import SimConfig, Simulator

RIGHT_ARM = {1, 3, 5, 7, 9, 11, 13}


@pytest.mark.parametrize("seed", [1, 2])
def test_paper_preset_flags_hard_wrist_hit_on_right_arm(seed):
    s = Simulator(SimConfig(seed=seed))
    det = Detector(DetectorConfig(), n_joints=len(s.joints))
    ids = np.array([j.id for j in s.joints])
    for _ in range(250):  # 2 s: the window fills, thresholds settle
        x = s.step()
        det.step(x.q, x.qd, x.tau, x.q_des)
    s.hit("r_arm_wr_p_link", intensity="hard")
    first = None
    for _ in range(100):
        x = s.step()
        out = det.step(x.q, x.qd, x.tau, x.q_des)
        flagged = set(ids[out.collision].tolist()) & RIGHT_ARM
        if flagged and first is None:
            first = (x.t, flagged)
    rec = s.hits[0]
    assert rec.t_contact is not None
    assert first is not None, "no right-arm joint flagged"
    assert first[0] - rec.t_contact <= 0.5
