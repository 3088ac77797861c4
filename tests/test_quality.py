"""The campaign's short suite (`python -m bench.quality --quick`) end to end: simulated
once and cached, every setting scored offline, closed loop, the paper's scenarios, and a
report with plots."""

import re

import pytest

from bench import quality
from bench.quality_runs import RunSpec, cache_path, load, simulate_cached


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
        m = re.match(r"^\| \**([\w.-]+)\** \| .* \| (\d+) \| [^|]+ \| [^|]+ \| (yes|no) \|$", line)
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
    assert abs(a["hit_jt_per_newton"][0]).max() > 0.05  # the wrist's load reaches the arm
    assert simulate_cached(spec, tmp_path).stat().st_mtime == path.stat().st_mtime
