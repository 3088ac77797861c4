"""The shipped detector default on the real simulator, in motion and closed loop.

The monitor's default for the simulator (`sim.robot.detector_calibration`, the winner of
`python -m bench.quality`) must stay quiet while the robot moves, where the paper's
preset cries wolf, and still flag a hard hit; under the `hold` policy the reaction must
not feed itself; a cleared stop must not re-latch while the robot is still.
"""

import numpy as np
import pytest
from polling import wait_for

from app.reaction import Reaction
from app.session import Session
from app.settings import AppSettings
from detector import Detector, DetectorConfig
from sim import SimConfig, Simulator
from sim.robot import detector_calibration, load_path_ids

WRIST = "r_arm_wr_p_link"
TELEOP = ({"r_arm_el_y": 0.8, "l_arm_sh_p1": 0.6}, {"r_arm_el_y": -0.6, "torso_y": 0.3})


def _shipped() -> DetectorConfig:
    return DetectorConfig(**detector_calibration())


def _drive(s, dets, seconds, teleop=False, on_cycle=None):
    """Step `s` for `seconds`; per detector the final flags (T, 29). Teleop: a new target
    every 1.5 s."""
    flags = {k: [] for k in dets}
    n = round(seconds / s.cfg.control_dt)
    for k in range(n):
        if teleop and k % round(1.5 / s.cfg.control_dt) == 0:
            s.set_targets(TELEOP[(k // 187) % 2])
        x = s.step()
        outs = {name: d.step(x.q, x.qd, x.tau, x.q_des) for name, d in dets.items()}
        for name, out in outs.items():
            flags[name].append(out.collision)
        if on_cycle is not None:
            on_cycle(x, outs)
    return {k: np.array(v) for k, v in flags.items()}


@pytest.mark.parametrize("motion", ["wave", "teleop"])
def test_shipped_default_is_quiet_in_motion_where_the_paper_preset_is_not(motion):
    s = Simulator(SimConfig(seed=7, motion="idle" if motion == "teleop" else motion))
    dets = {"paper": Detector(DetectorConfig(), 29), "shipped": Detector(_shipped(), 29)}
    flags = _drive(s, dets, 6.0, teleop=motion == "teleop")
    warm = 125  # the first second: the motion fades in, the windows fill
    assert flags["paper"][warm:].any(axis=1).sum() >= 10  # the preset: many false flags
    assert not flags["shipped"][warm:].any()


def test_a_motion_started_from_idle_raises_no_flag():
    # A scripted motion fades in from rest: its jerk (0.1-0.3 rad/s²) starts no grace, but
    # the torso and neck yaws' lag grows from nothing against thresholds at rest. The
    # start from rest is a commanded change (grace_trigger "jerk+start"); with "jerk"
    # alone about one start in five flags 30-40 ms after it (4 of these 16 here).
    shipped = _shipped()
    assert shipped.grace_trigger == "jerk+start"
    flagged = {"shipped": 0, "jerk only": 0}
    for seed in range(8):
        for motion in ("twist", "head_sweep"):
            s = Simulator(SimConfig(seed=seed, motion="idle"))
            dets = {
                "shipped": Detector(shipped, 29),
                "jerk only": Detector(shipped.replace(grace_trigger="jerk"), 29),
            }
            before = _drive(s, dets, 187 * 0.008)
            assert not before["shipped"][125:].any()
            s.set_motion(motion)
            after = _drive(s, dets, 0.8)
            for name, f in after.items():
                flagged[name] += bool(f.any())
    assert flagged["shipped"] == 0 and flagged["jerk only"] >= 2, flagged


def test_shipped_default_flags_a_hard_wrist_hit_while_waving():
    s = Simulator(SimConfig(seed=8, motion="wave"))
    det = {"shipped": Detector(_shipped(), 29)}
    _drive(s, det, 2.0)
    s.hit(WRIST, intensity="hard")
    after = _drive(s, det, 0.5)["shipped"]
    rec = s.hits[0]
    assert rec.t_contact is not None
    ids = np.array([j.id for j in s.joints])
    path = np.isin(ids, list(load_path_ids(WRIST, standing=False)))
    rows = np.flatnonzero(after[:, path].any(axis=1))
    assert rows.size, "no joint of the right arm flagged"
    t_first = 2.0 + (rows[0] + 1) * s.cfg.control_dt
    assert t_first - rec.t_contact <= 0.1


@pytest.mark.parametrize("motion", ["wave", "teleop"])
def test_hold_then_resume_does_not_flag_again_by_itself(motion):
    # Closed loop as in the session: detector → reaction (hold) → simulator hold/resume.
    s = Simulator(SimConfig(seed=9, motion="idle" if motion == "teleop" else motion))
    det = Detector(_shipped(), 29, joint_ids=[j.id for j in s.joints])
    reaction = Reaction([j.name for j in s.joints], "hold", hold_time=0.5)
    log = {"holds": 0, "resumes": 0, "flag_times": []}

    def react(x, outs):
        out = outs["d"]
        if out.collision.any():
            log["flag_times"].append(x.t)
        change = reaction.update(x.t, out.collision)
        if change.resume:
            s.resume(list(change.resume))
            log["resumes"] += 1
        if change.hold:
            s.hold(list(change.hold))
            log["holds"] += 1

    _drive(s, {"d": det}, 2.0, teleop=motion == "teleop", on_cycle=react)
    assert log["holds"] == 0, "held before any hit"
    s.hit(WRIST, intensity="hard")
    _drive(s, {"d": det}, 4.0, teleop=motion == "teleop", on_cycle=react)
    tc = s.hits[0].t_contact
    assert tc is not None and log["holds"] >= 1 and log["resumes"] >= 1
    late = [t for t in log["flag_times"] if t > tc + 0.5]
    assert not late, f"flags after the hit's own: {late[:5]}"
    assert not reaction.held.any()  # released, and the motion carries on


def test_clearing_a_latched_stop_while_still_does_not_latch_again():
    with Session(AppSettings(fast=True, seed=4, policy="stop")) as session:
        wait_for(lambda: session.t > 1.5)
        session.hit(WRIST, intensity="hard")
        wait_for(lambda: session.health()["stop_latched"], what="the stop latched")
        t = session.t
        wait_for(lambda: session.t > t + 1.5)  # the robot has come to rest, holding
        session.clear_stop()
        t = session.t
        assert not session.health()["stop_latched"]
        wait_for(lambda: session.t > t + 1.0)
        assert not session.health()["stop_latched"], "the stop latched again by itself"
