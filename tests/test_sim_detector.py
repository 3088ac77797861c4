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


def _run(s, dets, cycles):
    """Step the simulator `cycles` times; per detector, the cycles' final flags (T, 29)."""
    flags = {k: [] for k in dets}
    for _ in range(cycles):
        x = s.step()
        for k, d in dets.items():
            flags[k].append(d.step(x.q, x.qd, x.tau, x.q_des).collision)
    return {k: np.array(v) for k, v in flags.items()}


def test_calibration_silences_the_idle_robot_and_keeps_every_hit():
    # The monitor's default for the simulator: the preset plus a floor of 2.5
    # encoder counts on conditions 1 and 2 (sim.robot.detector_calibration).
    from sim.robot import detector_calibration

    cal = DetectorConfig(**detector_calibration())
    s = Simulator(SimConfig(seed=3))
    dets = {"paper": Detector(DetectorConfig(), 29), "calibrated": Detector(cal, 29)}
    idle = _run(s, dets, 1250)  # 10 s at rest
    assert idle["paper"][250:].any()  # the preset alone: encoder flicker flags idle joints
    assert not idle["calibrated"].any()
    for intensity in ("light", "medium", "hard"):
        s.hit("r_arm_wr_p_link", intensity=intensity)
        after = _run(s, dets, 60)["calibrated"]
        rec = s.hits[-1]
        first = np.flatnonzero(after.any(axis=1))
        assert rec.t_contact is not None and first.size, intensity
        t_flag = s.t - (60 - first[0] - 1) * s.cfg.control_dt
        assert t_flag - rec.t_contact <= 0.05, intensity
        _run(s, dets, 250)  # let the arm settle before the next hit


def test_hold_freezes_the_command_and_starts_no_cascade():
    # Holding at the commanded position (not the measured, gravity-sagged one)
    # leaves the held joints' targets where they were: no step for the detector.
    s = Simulator(SimConfig(seed=4))
    det = Detector(DetectorConfig(), 29)
    for _ in range(250):
        x = s.step()
        det.step(x.q, x.qd, x.tau, x.q_des)
    before = s.last.q_des.copy()
    s.hold([j.name for j in s.joints])
    flags = []
    for _ in range(250):
        x = s.step()
        flags.append(det.step(x.q, x.qd, x.tau, x.q_des).collision)
    np.testing.assert_array_equal(s.last.q_des, before)
    assert np.array(flags).sum() <= 5  # the preset's usual idle flicker, nothing more
