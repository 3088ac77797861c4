"""The campaign's short suite (`python -m bench.quality --quick`) end to end: simulated
once and cached, every setting scored offline, closed loop, the paper's scenarios, and a
report with plots."""

import re

import numpy as np
import pytest

from bench import quality
from bench.quality_runs import RunSpec, cache_path, load, simulate, simulate_cached
from sim import robot


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    cache = tmp_path_factory.mktemp("cache")
    args = ["--quick", "--jobs", "1", "--out", str(out), "--cache", str(cache)]
    assert quality.main(args) == 0
    return out, cache, args


def test_the_quick_campaign_writes_a_report_with_every_setting(campaign):
    out, _, _ = campaign
    text = (out / "quality-quick.md").read_text()
    for name in (
        "paper",
        "paper-any",
        "sliding-1.25",
        "command-aware",
        "residual",
        "either",
        "residual-adaptive",
        "either-adaptive",
        "servo-adaptive",
        "either-servo-adaptive",
        "torque-contact",
        "torque-collision",
    ):
        assert re.search(rf"^\| \**{re.escape(name)}\** \|", text, re.M), name
    assert "Winner: **" in text
    assert "Figure 2, idle" in text
    assert "Closed loop under the `hold` policy" in text
    for png in ("quality-fa-recall.png", "quality-latency.png", "quality-recall.png"):
        assert (out / png).stat().st_size > 1000


def test_the_paper_preset_cries_wolf_where_the_winner_does_not(campaign):
    out, _, _ = campaign
    rows = {}
    for line in (out / "quality-quick.md").read_text().splitlines():
        # ... | false alarms (count) | proximal | first on path | meets | above 3σ |
        row = r"^\| \**([\w.-]+)\** \| .* \| (\d+)(?: \| [^|]+){2} \| (yes|no) \| [^|]+ \|$"
        m = re.match(row, line)
        if m:
            rows[m.group(1)] = int(m.group(2))
    assert rows["paper"] > 0  # false alarms in a few seconds of motion
    winner = re.search(r"Winner: \*\*([\w.-]+)\*\*", (out / "quality-quick.md").read_text())
    assert rows[winner.group(1)] == 0


def test_a_second_run_scores_from_the_cache(campaign, capsys, tmp_path):
    _, cache, _ = campaign
    args = ["--quick", "--jobs", "1", "--out", str(tmp_path), "--cache", str(cache)]
    assert quality.main([*args, "--no-closed-loop"]) == 0
    assert "simulating 0 of" in capsys.readouterr().out


def test_a_cached_run_holds_signals_and_ground_truth(tmp_path):
    spec = RunSpec("wave", 100, True, 3.0, ((1.0, "r_arm_wr_p_link", "hard"),))
    path = simulate_cached(spec, tmp_path)
    assert path == cache_path(spec, tmp_path) and path.exists()
    a = load(path)
    assert a["q"].shape == a["q_des"].shape == (500, 29)  # 1 s warm-up + 3 s
    assert a["hit_status"].tolist() == ["done"]
    assert 1.0 < a["hit_t_contact"][0] - 1.0 < 1.2  # launched 1 s after the warm-up
    arm = [i for i, j in enumerate(robot.JOINTS) if j.name.startswith("r_arm_")]
    legs = [i for i, j in enumerate(robot.JOINTS) if "_leg_" in j.name]
    assert a["hit_load"][0, arm].max() > 1.0  # N·m: the wrist's load reaches the arm
    assert a["hit_load"][0, legs].max() == 0.0  # mounted: the pelvis holds it, not the legs
    assert simulate_cached(spec, tmp_path).stat().st_mtime == path.stat().st_mtime


def test_hit_loads_are_the_largest_cycle_mean_of_the_joint_torques():
    from bench.quality_truth import HitLoads
    from sim import HitForce, SimConfig, Simulator

    s = Simulator(SimConfig(seed=3))
    s.step()
    loads = HitLoads(s)
    rec = type("Rec", (), {"hit_id": 7})()
    point = s.data.xpos[s.model.body("r_arm_wr_p_link").id].copy()
    push = HitForce("r_arm_wr_p_link", point, np.array([0.0, 0.0, 10.0]))
    tau = loads.obs.torques(push.link, push.point, push.force)
    assert np.abs(tau).max() > 0.1
    dt, n = s.cfg.timestep, s.cfg.substeps
    loads(rec, 8 * s.cfg.control_dt, [push])  # one step of a cycle: 1/n of its mean
    loads(rec, 8 * s.cfg.control_dt + dt, [push, push])  # same cycle: 3 steps' worth
    loads(rec, 9 * s.cfg.control_dt, [push])  # the next cycle: smaller
    np.testing.assert_allclose(loads.peak(7), 3 * np.abs(tau) / n)
    assert not loads.peak(8).any()  # a hit that exerted nothing


def test_a_hit_is_observable_above_the_level_noise_passes_once_an_hour():
    """Gaussian noise on 29 joints at 125 Hz passes K_SIGMA once per hour on some joint; a
    load just below it is not observable, its size in σ is kept for the report; the load
    path includes the chains of the links the mallet really touched."""
    from scipy.stats import norm

    from bench.quality_truth import K_NOISE, K_SIGMA, hit_truth_arrays, torque_sigma
    from sim import SimConfig

    per_hour = 2 * norm.sf(K_SIGMA) * len(robot.JOINTS) * 125 * 3600
    assert per_hour == pytest.approx(1.0) and K_NOISE < K_SIGMA < 6.0
    sigma = torque_sigma(SimConfig())
    n = len(robot.JOINTS)
    loads = np.zeros((3, n))
    loads[0, 26] = 0.99 * K_SIGMA * sigma[26]  # torso yaw, just below
    loads[1, 26] = 1.01 * K_SIGMA * sigma[26]
    loads[2, 5] = -4.0 * sigma[5]  # the sign does not matter; 4σ: above 3σ only
    arrays = {
        "hit_id": np.array([1, 2, 3]),
        "hit_t_contact": np.array([1.0, 2.0, 3.0]),
        "hit_link": np.array(["chest_link"] * 3),
        "hit_intensity": np.array(["hard"] * 3),
        "hit_load": loads,
    }
    truth = hit_truth_arrays(arrays, False, "idle/mounted")
    assert [t.observable for t in truth] == [False, True, False]
    # The third hit, aimed at the chest, loaded an arm joint: the mallet met the arm.
    assert truth[0].load_path == {27} and truth[2].load_path == {27, robot.JOINT_IDS[5]}
    assert [round(t.load_sigmas, 2) for t in truth] == [
        round(0.99 * K_SIGMA, 2),
        round(1.01 * K_SIGMA, 2),
        4.0,
    ]


def test_an_either_setting_is_scored_on_exactly_the_flags_detect_gives(campaign):
    """score_file ORs two cached halves of an `either` setting: the residual half keeps
    what its flag reads of the rest (the adaptive limit's grace)."""
    from bench.quality_score import score_file, terms
    from bench.quality_settings import ADAPTIVE, BY_NAME, Fitted
    from detector import detect

    _, cache, _ = campaign
    path = sorted(p for p in cache.glob("report-teleop-*free*.npz"))[0]
    fitted = Fitted(tuple([3.0] * len(robot.JOINTS)), 3.0, True)
    cfg = BY_NAME["either-adaptive"].build(fitted)
    assert cfg is not None and cfg.grace == ADAPTIVE["grace"] > 0
    # A touchy limit (any new peak flags), so that the grace decides many flags.
    cfg = cfg.replace(residual_adaptive=1.0, residual_adaptive_floor=0.01)
    a = load(path)
    p, beta = terms(path)
    whole = detect(a["q"], a["qd"], a["tau"], a["q_des"], cfg, momentum=p, beta=beta)
    _, _, packed = score_file(path, {"x": cfg})
    start = len(a["t"]) - packed["x"].shape[0]
    flags = np.unpackbits(packed["x"], axis=1, count=len(robot.JOINTS)).astype(bool)
    np.testing.assert_array_equal(flags, whole.collision[start:])
    # The case exercises the grace: without it the residual's adaptive limit flags more.
    res = cfg.replace(mode="residual")
    sig = (a["q"], a["qd"], a["tau"], a["q_des"])
    graced = detect(*sig, res, momentum=p, beta=beta).collision[start:]
    ungraced = detect(*sig, res.replace(grace=0.0), momentum=p, beta=beta).collision[start:]
    assert ungraced.sum() > graced.sum()


def test_a_touch_between_two_samples_is_a_self_contact():
    """Held-out teleop, seed 400: the right wrist brushes the thigh for 7 physics steps
    inside one 8 ms cycle, with no contact at either cycle's end; the detector flags it,
    so the campaign must know it for a contact, not score a false alarm."""
    a = simulate(RunSpec("teleop", 400, True, 60.45, (), "holdout"))
    k = int(np.searchsorted(a["t"], 61.42))
    assert a["self_contact"][k - 1 : k + 1].any()
    assert not a["self_contact"][k - 40 : k - 2].any()


def test_held_out_seeds_are_none_of_the_campaigns():
    from bench.quality_holdout import holdout_specs, main
    from bench.quality_suite import full_suite

    campaign = {(s.seed, s.mounted) for s in full_suite(minutes=30.0)}
    held = holdout_specs(200) + holdout_specs(300)
    assert len(held) == 2 * (7 * 5 + 6 * 5) and not {(s.seed, s.mounted) for s in held} & campaign
    with pytest.raises(SystemExit):
        main(["--base", "150"])  # a reported seed range is not held out
