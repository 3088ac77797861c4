"""Servo signals: holding a pose, determinism, quantisation and glitches, motions, hooks."""

import numpy as np
import pytest

from sim import SimConfig, Simulator, robot

LSB_Q = np.array([j.servo_class.position_lsb for j in robot.JOINTS])
LSB_TAU = np.array([j.servo_class.torque_lsb for j in robot.JOINTS])


@pytest.fixture(scope="module")
def idle_run():
    """10 s of idle (1250 cycles) with the self-contacts seen at every cycle."""
    s = Simulator(SimConfig(seed=3))
    samples, self_contacts = [], set()
    for _ in range(1250):
        samples.append(s.step())
        self_contacts.update(s.self_contacts())
    return s, samples, self_contacts


def _arr(samples, field):
    return np.array([getattr(x, field) for x in samples])


def test_holds_pose_for_10_s(idle_run):
    _, samples, self_contacts = idle_run
    assert samples[-1].t == pytest.approx(10.0)
    err = np.abs(_arr(samples, "q") - _arr(samples, "q_des"))
    assert err.max() < 0.01  # rad: only the servos' gravity sag
    q_des = _arr(samples, "q_des")
    assert np.ptp(q_des, axis=0).max() == 0.0
    drift = np.abs(_arr(samples[-125:], "q").mean(0) - _arr(samples[125:250], "q").mean(0))
    assert drift.max() < 1e-3
    assert self_contacts == set()


def test_positions_are_quantised_to_the_encoder(idle_run):
    _, samples, _ = idle_run
    q = _arr(samples, "q")
    counts = q / LSB_Q
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    # The encoder jitters by a count now and then: quantised, but not frozen.
    assert (np.diff(np.round(counts), axis=0) != 0).any(axis=0).sum() > 20
    qd = _arr(samples, "qd")
    lsb_qd = np.array([j.servo_class.velocity_lsb for j in robot.JOINTS])
    np.testing.assert_allclose(qd / lsb_qd, np.round(qd / lsb_qd), atol=1e-6)


def test_torque_quantised_noisy_with_single_sample_glitches(idle_run):
    s, samples, _ = idle_run
    tau = _arr(samples, "tau")
    units = tau / LSB_TAU
    on_grid = np.isclose(units, np.round(units), atol=1e-6)
    assert on_grid.mean() > 0.99
    # Noise: the reading varies around the true (gravity) torque by about an LSB.
    _, _, true_tau = s.true_state()
    median = np.median(tau, axis=0)
    assert np.all(np.abs(median - true_tau) < 0.05 * np.maximum(1, np.abs(true_tau)) + 3 * LSB_TAU)
    sigma = 1.4826 * np.median(np.abs(tau - median), axis=0) / LSB_TAU
    assert np.all((sigma > 0.3) & (sigma < 3))
    # Glitches: off the current grid, far from both neighbours, alone.
    off = ~on_grid
    k, j = np.nonzero(off[1:-1])
    k = k + 1
    assert len(k) > 20  # rate 0.002 x 29 joints x 1250 cycles: about 70
    jump = np.minimum(np.abs(tau[k, j] - tau[k - 1, j]), np.abs(tau[k, j] - tau[k + 1, j]))
    assert np.all(jump > 12 * LSB_TAU[j])  # smallest glitch: 0.2 x 0.3 x limit, 14-19 LSB


def test_no_glitches_when_rate_is_zero():
    s = Simulator(SimConfig(seed=3, glitch_rate=0.0))
    tau = np.array([s.step().tau for _ in range(250)])
    units = tau / LSB_TAU
    np.testing.assert_allclose(units, np.round(units), atol=1e-6)


def _record(seed, hit):
    s = Simulator(SimConfig(seed=seed))
    out = []
    for k in range(150):
        if hit and k == 50:
            s.hit("r_arm_wr_p_link", intensity="medium")
        x = s.step()
        out.append(np.concatenate([x.q, x.qd, x.tau, x.q_des, [x.t]]))
    return np.array(out), [h.to_dict() for h in s.hits]


def test_same_seed_bit_identical_samples():
    a, hits_a = _record(11, hit=True)
    b, hits_b = _record(11, hit=True)
    assert np.array_equal(a, b)
    assert hits_a == hits_b and hits_a[0]["t_contact"] is not None
    c, _ = _record(12, hit=True)
    assert not np.array_equal(a, c)


MOTION_JOINTS = {
    "head_sweep": ["head_y"],
    "wave": ["r_arm_el_y", "r_arm_wr_r"],
    "squat": ["r_leg_kn_p", "l_leg_kn_p", "r_leg_hip_p", "r_arm_sh_p1"],
    "twist": ["torso_y", "head_y"],
}


@pytest.mark.parametrize("motion", sorted(MOTION_JOINTS))
def test_each_motion_tracks_its_target(motion):
    s = Simulator(SimConfig(seed=1, motion=motion))
    samples = s.run(4.0)
    q, q_des = _arr(samples, "q"), _arr(samples, "q_des")
    for name in MOTION_JOINTS[motion]:
        i = s.joint_index(name)
        assert np.ptp(q[125:, i]) > 0.3, f"{name} does not move in {motion}"
    assert np.abs(q - q_des).max() < 0.05
    speed = np.abs(np.diff(q_des, axis=0)).max(axis=0) / s.cfg.control_dt
    assert np.all(speed <= np.array([0.5 * j.servo_class.speed for j in s.joints]) + 1e-6)
    assert s.self_contacts() == []


def test_teleop_targets_reached_smoothly():
    s = Simulator(SimConfig(seed=1))
    s.step()
    s.set_targets({"r_arm_el_y": 0.8, 28: -1.0})
    assert s.motion == "teleop"
    samples = s.run(2.5)
    q = samples[-1].q
    assert q[s.joint_index("r_arm_el_y")] == pytest.approx(0.8, abs=0.01)
    assert q[s.joint_index("head_y")] == pytest.approx(-1.0, abs=0.01)
    q_des = _arr(samples, "q_des")
    accel = np.abs(np.diff(q_des, n=2, axis=0)).max() / s.cfg.control_dt**2
    assert accel < 10.0  # rad/s²: no steps in the desired position
    with pytest.raises(ValueError, match="r_arm_el_y"):
        s.set_targets({"r_arm_el_y": 3.0})
    with pytest.raises(ValueError, match="bogus"):
        s.set_targets({"bogus": 0.0})
    with pytest.raises(ValueError, match="dance"):
        s.set_motion("dance")
    assert set(s.motions) >= {"idle", "head_sweep", "wave", "squat"}


def test_hold_lower_gains_resume():
    s = Simulator(SimConfig(seed=1, motion="head_sweep"))
    s.run(1.5)
    i = s.joint_index("head_y")
    s.hold(["head_y"])
    assert s.held == ("head_y",)
    held = _arr(s.run(0.5), "q_des")[:, i]
    assert np.ptp(held) == 0.0
    s.resume()
    moving = _arr(s.run(1.0), "q_des")[:, i]
    assert np.ptp(moving) > 0.2

    s.set_motion("idle")
    s.run(1.5)
    e = s.joint_index(7)  # right elbow yaw: holds the forearm against gravity
    sag = abs(s.step().q[e] - s.last.q_des[e])
    s.lower_gains([7], 0.2)
    assert s.gain_factors[e] == 0.2
    low = _arr(s.run(1.0), "q")[-10:, e].mean() - s.last.q_des[e]
    assert abs(low) > 3 * sag
    s.resume([7])
    back = s.run(1.5)[-1]
    assert abs(back.q[e] - back.q_des[e]) < 1.5 * sag + 1e-4
    with pytest.raises(ValueError, match="factor"):
        s.lower_gains([7], 0.0)
    with pytest.raises(ValueError, match="nope"):
        s.hold(["nope"])
