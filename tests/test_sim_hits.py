"""The virtual mallet and the force pulse: ground truth and what the joints feel."""

import json
import math

import numpy as np
import pytest
from scipy.signal import medfilt

from sim import SimConfig, Simulator

WRIST = "r_arm_wr_p_link"


def _torques(samples):
    # A 3-sample median removes the sensor's single-sample glitches before comparing.
    return medfilt(np.array([x.tau for x in samples]), (3, 1))


@pytest.fixture(scope="module")
def wrist_hit():
    s = Simulator(SimConfig(seed=5))
    idle = s.run(1.0)
    hid = s.hit(WRIST, intensity="hard")
    after = s.run(0.6)
    return s, hid, idle, after


def test_wrist_hit_records_contact(wrist_hit):
    s, hid, _, _ = wrist_hit
    (rec,) = s.hits
    assert rec.hit_id == hid and rec.link == WRIST and rec.status == "done"
    assert rec.t_launch == pytest.approx(1.0)
    assert rec.t_launch < rec.t_contact < rec.t_end < rec.t_contact + 0.05
    assert WRIST in rec.contact_links
    assert rec.peak_force > 100.0  # N
    assert 1.0 < rec.impulse < 5.0  # N·s: about the head's momentum (0.5 kg x 4 m/s) and more
    d = np.asarray(rec.direction)
    assert np.linalg.norm(d) == pytest.approx(1.0)
    # The point is on the wrist's surface, in front of the robot's right side.
    assert rec.point[0] > 0.1 and rec.point[1] < -0.1
    json.dumps(rec.to_dict(), allow_nan=False)


def test_wrist_hit_makes_torque_transient_on_9_11_13(wrist_hit):
    s, _, idle, after = wrist_hit
    base = _torques(idle[-60:])
    median = np.median(base, axis=0)
    sigma = 1.4826 * np.median(np.abs(base - median), axis=0)
    sigma = np.maximum(sigma, [j.servo_class.torque_lsb for j in s.joints])
    peak = np.abs(_torques(after[:40]) - median).max(axis=0)
    for jid in (9, 11, 13):
        i = s.joint_index(jid)
        assert peak[i] > 8 * sigma[i], f"joint {jid}: {peak[i]:.3f} vs noise {sigma[i]:.3f}"
    # A hit on the right wrist leaves the left leg alone.
    for jid in (18, 20, 22):
        i = s.joint_index(jid)
        assert peak[i] < 6 * sigma[i]


def test_mallet_hits_once_and_leaves(wrist_hit):
    s, _, _, after = wrist_hit
    pelvis = s.data.body("pelvis_link").xpos
    assert np.linalg.norm(s.data.body("mallet").xpos - pelvis) > 3.0
    assert not s.hit_active
    assert all(b not in ("mallet",) for pair in s.contacts() for b in pair)
    # The arm settles back onto its desired pose: nothing keeps pushing it.
    q, q_des = after[-1].q, after[-1].q_des
    assert np.abs(q - q_des).max() < 0.01


def _peak(link, intensity):
    s = Simulator(SimConfig(seed=2))
    s.run(0.2)
    s.hit(link, intensity=intensity)
    s.run(0.25)
    return s.hits[0]


@pytest.mark.parametrize("link", [WRIST, "r_leg_hip_p_link", "head_p_link"])
def test_intensities_are_ordered(link):
    recs = [_peak(link, i) for i in ("light", "medium", "hard")]
    assert all(r.t_contact is not None for r in recs)
    forces = [r.peak_force for r in recs]
    impulses = [r.impulse for r in recs]
    assert forces[0] < forces[1] < forces[2]
    assert impulses[0] < impulses[1] < impulses[2]
    assert forces[0] > 30.0


def test_pulse_mode_is_exact_and_repeatable():
    def run():
        s = Simulator(SimConfig(seed=4, glitch_rate=0.0))
        s.run(0.5)
        s.hit(WRIST, mode="pulse", impulse=0.8, duration=0.01, direction=(0, 1, 0))
        samples = s.run(0.3)
        return s, samples

    s, samples = run()
    (rec,) = s.hits
    assert rec.mode == "pulse" and rec.status == "done"
    assert rec.impulse == pytest.approx(0.8, rel=1e-9)
    assert rec.peak_force == pytest.approx(math.pi * 0.8 / (2 * 0.01), rel=0.02)
    assert rec.t_end - rec.t_contact == pytest.approx(0.01)
    i = s.joint_index(11)
    tau = np.array([x.tau[i] for x in samples])
    assert np.ptp(tau) > 0.5
    _, samples2 = run()
    assert np.array_equal(tau, np.array([x.tau[i] for x in samples2]))


def test_explicit_speed_point_direction_and_at():
    s = Simulator(SimConfig(seed=1))
    s.run(0.1)
    pelvis = s.data.body("pelvis_link").xpos
    hid = s.hit("chest_link", speed=1.5, direction=(-1, 0, 0), at=0.5)
    s.run(0.3)
    assert s.hits[0].t_launch is None  # not yet
    s.run(0.5)
    rec = s.hits[0]
    assert rec.hit_id == hid and rec.speed == 1.5
    assert rec.t_launch == pytest.approx(0.5, abs=0.008)
    assert rec.t_contact is not None and rec.point[0] > pelvis[0]
    s.hit(WRIST, impulse=1.0)  # mallet momentum 1 N·s -> 2 m/s
    assert s.hits[-1].speed == pytest.approx(2.0)
    point = np.asarray(s.hits[0].point)
    s.hit("chest_link", point=point, speed=1.0)
    s.run(0.4)
    assert all(r.status == "done" for r in s.hits)


def test_three_hits_in_fast_succession():
    s = Simulator(SimConfig(seed=1))
    s.run(0.2)
    for k, (link, intensity) in enumerate(
        [(WRIST, "light"), ("l_leg_hip_y_link", "medium"), ("r_leg_an_r_link", "hard")]
    ):
        s.hit(link, intensity=intensity, at=0.2 + 0.02 * k)
    s.run(0.5)
    assert [r.status for r in s.hits] == ["done"] * 3
    assert [r.t_contact < 0.3 for r in s.hits] == [True] * 3


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"link": "r_arm_hand_link"}, "r_arm_hand_link"),
        ({"link": "imu_link"}, "imu_link"),
        ({"link": WRIST, "intensity": "brutal"}, "intensity"),
        ({"link": WRIST, "speed": 1.0, "impulse": 1.0}, "speed or impulse"),
        ({"link": WRIST, "speed": -1.0}, "speed"),
        ({"link": WRIST, "mode": "laser"}, "mode"),
        ({"link": WRIST, "direction": (0, 0, 0)}, "direction"),
        ({"link": WRIST, "point": (0, float("nan"), 0)}, "point"),
        ({"link": WRIST, "point": (100.0, 100.0, 100.0)}, r"point: \d+ m away from r_arm_wr"),
        ({"link": WRIST, "mode": "pulse", "speed": 1.0}, "speed"),
        ({"link": WRIST, "at": "soon"}, "at"),
    ],
)
def test_bad_hits_raise_naming_the_problem(kwargs, message):
    s = Simulator(SimConfig())
    with pytest.raises(ValueError, match=message):
        s.hit(**kwargs)
    assert s.hits == []
    s.step()  # still runs


def test_a_head_that_would_start_inside_a_neighbour_starts_clear_of_it():
    """A click on the left wrist seen from the side: 30 mm before the point, the 64 mm head
    overlapped the elbow, was thrown out with 18 kN and struck three links at once."""
    sim = Simulator(SimConfig(seed=1))
    for _ in range(40):
        sim.step()
    link, vec = "l_arm_wr_r_link", np.array([0.0, -1.0, 0.0])
    body = sim.model.body(link).id
    point = sim._hits._ray_to_link(sim.data.xpos[body], vec, body)
    hid = sim.hit(link, intensity="hard", point=point, direction=vec)
    for _ in range(60):
        sim.step()
    rec = next(h for h in sim.hits if h.hit_id == hid)
    assert rec.t_contact is not None and rec.t_contact > rec.t_launch  # it flew first
    assert rec.peak_force < 3000.0 and rec.contact_links[0] == link, rec


def test_times_are_to_the_ns():
    """Cycles × 8 ms as floats read 14.136000000000001 s: every time the simulator
    records is rounded to the ns, so the API and the files show 14.136."""
    sim = Simulator(SimConfig(seed=3))
    for _ in range(1767):
        sim.step()
    assert sim.t == 14.136 and sim.last.t == 14.136
    hid = sim.hit("r_arm_wr_p_link", intensity="hard")
    for _ in range(60):
        sim.step()
    rec = next(h for h in sim.hits if h.hit_id == hid).to_dict()
    for key in ("t_request", "t_launch", "t_contact", "t_end"):
        assert rec[key] is not None and rec[key] == round(rec[key], 9), (key, rec[key])
        assert len(repr(rec[key]).split(".")[-1]) <= 9, (key, rec[key])


def test_force_hook_reports_the_forces_on_the_link():
    s = Simulator(SimConfig(seed=5))
    seen = []
    s.watch_hit_forces(lambda rec, t0, forces: seen.append((rec.hit_id, t0, forces)))
    s.run(0.2)
    hid = s.hit(WRIST, intensity="hard")
    s.run(0.4)
    (rec,) = s.hits
    assert seen and {h for h, _, _ in seen} == {hid}
    assert seen[0][1] == rec.t_contact  # the first step with contact
    d = np.asarray(rec.direction)
    totals = [sum(f.force for f in forces) for _, _, forces in seen]
    # The force on the link pushes it along the swing, as hard as the normal forces add up.
    assert all(t @ d > 0 for t in totals)
    assert max(np.linalg.norm(t) for t in totals) >= rec.peak_force
    assert {f.link for _, _, forces in seen for f in forces} <= set(rec.contact_links)
    s.watch_hit_forces(None)
    s.hit(WRIST, intensity="hard")
    s.run(0.4)
    assert {h for h, _, _ in seen} == {hid}


def test_force_hook_sees_a_pulse_exactly():
    s = Simulator(SimConfig(seed=5))
    seen = []
    s.watch_hit_forces(lambda rec, t0, forces: seen.append(forces))
    s.hit(WRIST, mode="pulse", impulse=1.2, duration=0.01)
    s.run(0.1)
    assert len(seen) == 10  # one per 1 ms physics step
    impulse = sum(np.linalg.norm(f.force) for (f,) in seen) * s.cfg.timestep
    assert impulse == pytest.approx(1.2)


def test_watching_self_contact_changes_no_bit_of_the_physics():
    def run(watch):
        s = Simulator(SimConfig(seed=2, motion="wave"))
        s.watch_self_contact(watch)
        return np.array([x.tau for x in s.run(0.5)]), s

    plain, _ = run(False)
    watched, s = run(True)
    np.testing.assert_array_equal(plain, watched)
    assert s.self_contact_in_cycle is False
