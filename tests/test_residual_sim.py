"""The momentum residual on the real simulator: perturbed MuJoCo model, observer, monitor."""

import tomllib
from pathlib import Path

import mujoco
import numpy as np
import pytest

from app.calibrate import simulate_run
from detector import DetectorConfig, detect
from detector.residual import residual_series
from sim import SimConfig, Simulator, robot
from sim.dynamics import (
    DynamicsModel,
    MomentumTerms,
    PerturbConfig,
    contact_jacobian_torque,
    offline_terms,
    sole_wrenches,
)

SHIPPED = Path(__file__).resolve().parent.parent / "configs" / "residual.toml"
ARM = [robot.JOINT_IDS.index(i) for i in (1, 3, 5, 7)]  # right shoulder and elbow


def _arrays(samples):
    return {k: np.array([getattr(s, k) for s in samples]) for k in ("q", "qd", "tau", "q_des")}


@pytest.fixture(scope="module")
def dyn():
    return DynamicsModel()


@pytest.fixture(scope="module")
def free_runs():
    """Contact-free wave and teleop, 3 s each after the warm-up (seed 7)."""
    return {m: simulate_run(m, seed=7, seconds=3.0) for m in ("wave", "teleop")}


@pytest.fixture(scope="module")
def wave_hit(dyn):
    """A medium hit on the right wrist while waving (seed 7): signals, the perturbed
    model's terms and the contact time."""
    s = Simulator(SimConfig(seed=7, motion="wave"))
    s.hit("r_arm_wr_p_link", intensity="medium", at=1.5)
    x = _arrays(s.run(2.2))
    p, b = offline_terms(x, model=dyn)
    return x, p, b, s.hits[0].t_contact


def test_the_model_is_perturbed_by_10_to_20_percent(dyn):
    true = Simulator(SimConfig()).model
    for name in ("r_arm_el_y_link", "pelvis_link", "r_leg_kn_p_link"):
        ratio = dyn.model.body(name).mass[0] / true.body(name).mass[0]
        assert 0.1 - 1e-9 <= abs(ratio - 1) <= 0.2 + 1e-9
    for f in (dyn.damping_factor, dyn.armature_factor, dyn.inertia_factor):
        assert ((np.abs(f - 1) >= 0.1 - 1e-12) & (np.abs(f - 1) <= 0.2 + 1e-12)).all()
    # Fixed by its own seed, not by the simulator's.
    assert np.array_equal(DynamicsModel().mass_factor, dyn.mass_factor)
    assert not np.array_equal(
        DynamicsModel(perturb=PerturbConfig(seed=1)).mass_factor, dyn.mass_factor
    )


def test_exact_model_balances_the_true_dynamics():
    """With the exact model and true signals, ṗ = τ − β holds to the servo-lag residue."""
    s = Simulator(SimConfig(seed=1, motion="wave"))
    terms = MomentumTerms(DynamicsModel(perturb=PerturbConfig(spread=(0.0, 0.0))))
    p, b, tau = [], [], []
    for _ in range(250):
        s.step()
        q, qd, t = s.true_state()
        pk, bk = terms.step(q, qd)
        p.append(pk), b.append(bk), tau.append(t)
    p, b, tau = map(np.array, (p, b, tau))
    e = (p[126:] - p[125:-1]) / 0.008 - tau[126:] + b[126:]
    assert np.abs(e).max() < 1.0  # N·m, while the elbow's torque swings by several N·m
    assert np.ptp(tau[125:, robot.JOINT_IDS.index(7)]) > 2.0


def test_residual_is_small_in_free_motion_and_rises_on_a_hit(free_runs, wave_hit):
    quiet = np.zeros(len(robot.JOINTS))
    for run in free_runs.values():
        r, _ = residual_series(run["tau"], run["momentum"], run["beta"], 50.0, 5, 0.008)
        quiet = np.maximum(quiet, np.abs(r[125:]).max(axis=0))
    assert quiet.max() < 2.5  # N·m: the perturbed model's error while moving, teleop included
    x, p, b, t_c = wave_hit
    r, _ = residual_series(x["tau"], p, b, 50.0, 5, 0.008)
    window = slice(round(t_c / 0.008), round((t_c + 0.1) / 0.008))
    peak = np.abs(r[window]).max(axis=0)
    assert (peak[ARM] > 3 * np.maximum(quiet[ARM], 0.3)).sum() >= 2
    assert peak[ARM].max() > 5.0


def test_servo_law_residual_is_quieter_in_free_motion_and_rises_on_a_hit(free_runs, wave_hit):
    det = tomllib.loads(SHIPPED.read_text())["detector"]
    keys = ("residual_gate", "residual_servo_kp", "residual_servo_kv", "residual_servo_limit")
    servo = [np.array(det[k]) for k in keys]

    def series(x, p, b, torque):
        return residual_series(
            x["tau"], p, b, 100.0, 1, 0.008, *servo, q=x["q"], qd=x["qd"], q_des=x["q_des"],
            torque=torque,
        )[0]  # fmt: skip

    quiet = {t: np.zeros(len(robot.JOINTS)) for t in ("reading", "servo")}
    for run in free_runs.values():
        for t in quiet:
            r = series(run, run["momentum"], run["beta"], t)
            quiet[t] = np.maximum(quiet[t], np.abs(r[125:]).max(axis=0))
    # Free motion, teleop included: no reading quantum in the law, so most joints are
    # quieter, and none is far louder (the model's error is the same in both).
    assert (quiet["servo"] < quiet["reading"]).mean() > 0.7
    assert (quiet["servo"] < 1.5 * quiet["reading"] + 0.05).all()
    x, p, b, t_c = wave_hit
    r = series(x, p, b, "servo")
    window = slice(round(t_c / 0.008), round((t_c + 0.1) / 0.008))
    peak = np.abs(r[window]).max(axis=0)
    assert (peak[ARM] > 3 * np.maximum(quiet["servo"][ARM], 0.3)).sum() >= 2
    assert peak[ARM].max() > 5.0


def test_shipped_calibration_flags_a_light_hit_and_nothing_else(dyn):
    det = tomllib.loads(SHIPPED.read_text())["detector"]
    cfg = DetectorConfig(**det)
    s = Simulator(SimConfig(seed=8, motion="wave"))
    s.hit("r_arm_wr_p_link", intensity="light", at=2.0)
    x = _arrays(s.run(2.6))
    p, b = offline_terms(x, model=dyn)
    out = detect(x["q"], x["qd"], x["tau"], x["q_des"], cfg, momentum=p, beta=b)
    t = np.array([(k + 1) * 0.008 for k in range(len(x["q"]))])
    t_c = s.hits[0].t_contact
    assert not out.collision[t < t_c].any()  # 2 s of waving: no false flag
    hit = out.collision[(t >= t_c) & (t < t_c + 0.1)]
    assert hit[:, ARM].any()


def test_streaming_source_terms_equal_offline_terms_from_the_recorded_joints():
    from app.sources import SimSource

    src = SimSource(seed=4)
    src.simulator.set_motion("twist")
    src.set_dynamics(True)
    cycles = [src.next_cycle() for _ in range(150)]
    keys = ("q", "qd", "q_des", "momentum", "beta")
    x = {k: np.array([getattr(c, k) for c in cycles]) for k in keys}
    p, b = offline_terms(x)
    np.testing.assert_array_equal(p, x["momentum"])
    np.testing.assert_array_equal(b, x["beta"])
    src.set_dynamics(False)
    assert src.next_cycle().momentum is None


def test_session_runs_the_residual_mode_live():
    from polling import wait_for

    from app.session import Session
    from app.settings import AppSettings

    det = tomllib.loads(SHIPPED.read_text())["detector"]
    settings = AppSettings(fast=True, headless=True, seed=3, detector=det)
    with Session(settings) as session:
        c = wait_for(lambda: (x := session.latest_cycle()) is not None and x.t > 1.0 and x)
        assert np.abs(c.out.residual).max() > 0 and not c.out.collision.any()
        assert session._source.wants_dynamics
        joints = session.state()["joints"]
        assert any(j["residual"] != 0 for j in joints) and not any(
            j["residual_flag"] for j in joints
        )
        # Each joint's limit: the shipped adaptive one, at most its calibrated threshold ×
        # margin and at least the floor; |r| is under it. Without the adaptive limit it is
        # the static one.
        cfg = session.config()
        static = [cfg["residual_margin"] * v for v in det["residual_threshold"]]
        limits = [j["residual_limit"] for j in joints]
        assert cfg["residual_adaptive"] > 0 and limits != pytest.approx(static)
        floor = cfg["residual_adaptive_floor"]
        assert all(floor <= lim <= s + 1e-9 for lim, s in zip(limits, static))
        assert all(abs(j["residual"]) <= j["residual_limit"] for j in joints)
        session.set_config({"residual_adaptive": 0.0})

        def static_limits():
            got = [j["residual_limit"] for j in session.state()["joints"]]
            return got == pytest.approx(static)

        wait_for(static_limits, what="the static limits after the adaptive one is off")
        session.set_config({"mode": "conditions"})
        assert not session._source.wants_dynamics
        session.set_config({"mode": "either"})
        assert session._source.wants_dynamics


def test_contact_jacobian_torque():
    s = Simulator(SimConfig())
    s.step()
    m, d = s.model, s.data
    chest = m.body("chest_link").id
    point = d.xipos[chest]
    # A force through the torso's yaw axis: no joint can feel it on the mounted robot.
    jt = contact_jacobian_torque(m, d, "chest_link", point, np.array([-50.0, 0.0, 0.0]))
    assert np.abs(jt).max() < 1e-6 * 50
    wrist = m.body("r_arm_wr_p_link").id
    jt = contact_jacobian_torque(m, d, wrist, d.xipos[wrist], np.array([0.0, 50.0, 0.0]))
    chain = {
        robot.joint_by_link(x).id
        for x in robot.chain_links("r_arm_wr_p_link")
        if robot.joint_by_link(x)
    }
    ids = np.array(robot.JOINT_IDS)
    assert np.abs(jt[~np.isin(ids, list(chain))]).max() == 0
    assert np.abs(jt).max() > 5


def test_free_standing_robot_ground_reaction_is_compensated():
    s = Simulator(SimConfig(seed=2, mounted=False, motion="squat"))
    s.hit("chest_link", intensity="medium", at=3.0)
    kinds = {"ft": (None, True), "raw": (None, False), "stance": ("right", True)}
    terms = {k: MomentumTerms(DynamicsModel(mounted=False), stance=v[0]) for k, v in kinds.items()}
    rows = {k: [] for k in kinds}
    tau = []
    for _ in range(450):
        x = s.step()
        w = sole_wrenches(s.model, s.data)
        for k, (_, comp) in kinds.items():
            args = (x.q, x.qd, s.data.qpos[:7], s.data.qvel[:6], w if comp else None, x.q_des)
            rows[k].append(terms[k].step(*args))
        tau.append(x.tau)
    total = mujoco.mj_getTotalmass(s.model) - 0.5 * s.cfg.n_mallets
    assert w[:, 2].sum() == pytest.approx(total * 9.81, rel=0.25)  # the soles carry the robot
    tau = np.array(tau)
    r = {}
    for k in kinds:
        p, b = (np.array(v) for v in zip(*rows[k]))
        r[k] = residual_series(tau, p, b, 50.0, 5, 0.008)[0]
    legs = [i for i, j in enumerate(robot.JOINTS) if "_leg_" in j.name]
    t_c = s.hits[0].t_contact
    free, hit = slice(150, round(t_c / 0.008)), slice(round(t_c / 0.008), 400)
    assert np.abs(r["raw"][free, legs]).max() > 15.0  # uncompensated: the ground reaction
    assert np.abs(r["ft"][free, legs]).max() < 3.0
    assert np.abs(r["stance"][free, legs]).max() < 3.5
    # The chest hit: the pelvis-rooted residual hardly sees it, the stance leg does.
    ankle = robot.JOINT_IDS.index(robot.joint_by_name("r_leg_an_p").id)
    assert np.abs(r["stance"][hit, ankle]).max() > 5 * np.abs(r["stance"][free, legs]).max()
    assert np.abs(r["ft"][hit, legs]).max() < np.abs(r["stance"][hit, ankle]).max() / 5
    with pytest.raises(ValueError, match="base_qpos and base_qvel"):
        terms["ft"].step(x.q, x.qd)
    with pytest.raises(ValueError, match="stance must be one of"):
        MomentumTerms(DynamicsModel(), stance="right")  # mounted: no stance


def test_session_refuses_a_residual_mode_it_cannot_feed():
    from app.errors import InvalidInput
    from app.replay import ArraySource
    from app.session import Session
    from app.settings import AppSettings
    from app.sources import SimSource

    # Six of the joints: not the simulated THORMANG3, which a replay can model.
    joints = SimSource(seed=0).joints[:6]
    t = np.arange(1, 51) * 0.008
    z = np.zeros((50, len(joints)))
    det = {**tomllib.loads(SHIPPED.read_text())["detector"], "residual_threshold": [1.0] * 6}
    det = {k: v for k, v in det.items() if k == "mode" or k == "residual_threshold"}
    with pytest.raises(InvalidInput, match="cannot compute"):
        Session(AppSettings(detector=det), source=ArraySource(joints, t, z, z, z, z))
    session = Session(AppSettings(), source=ArraySource(joints, t, z, z, z, z))
    with pytest.raises(InvalidInput, match="cannot compute"):
        session.set_config({"mode": "either", "residual_threshold": [1.0] * len(joints)})
    # The simulated THORMANG3's joints: a model exists, but no thresholds were given.
    everyone = SimSource(seed=0).joints
    zz = np.zeros((50, len(everyone)))
    arrays = ArraySource(everyone, t, zz, zz, zz, zz)
    assert arrays.has_dynamics
    with pytest.raises(InvalidInput, match="residual_threshold is required"):
        Session(AppSettings(), source=arrays).set_config({"mode": "residual"})


@pytest.mark.parametrize("with_q_des", [True, False])
def test_offline_terms_equal_the_streaming_terms_with_gaps(dyn, with_q_des):
    """`offline_terms` (the model per cycle, the servo-lag and trapezoid on whole arrays)
    gives what `MomentumTerms.step` gives cycle by cycle, across non-finite cycles too."""
    s = Simulator(SimConfig(seed=5, motion="wave"))
    x = _arrays(s.run(1.2))
    x["q"][40, 3] = np.nan  # one joint's reading lost: the next cycle re-anchors
    x["qd"][41:43] = np.inf
    if not with_q_des:
        del x["q_des"]
    p, b = offline_terms(x, model=dyn)
    terms = MomentumTerms(dyn)
    q_des = x.get("q_des")
    ref = [
        terms.step(x["q"][k], x["qd"][k], q_des=None if q_des is None else q_des[k])
        for k in range(len(x["q"]))
    ]
    np.testing.assert_array_equal(p, np.array([r[0] for r in ref]))
    np.testing.assert_array_equal(b, np.array([r[1] for r in ref]))
    assert np.isfinite(b[45:]).all() and not np.isfinite(b[40]).all()
