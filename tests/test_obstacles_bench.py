"""Smoke test of the obstacle campaign (bench/quality_obstacles.py): one scenario, two
policies, real simulator and detector."""

from __future__ import annotations

from bench.quality_obstacles import Scenario, report, run, summarise


def test_one_scenario_gives_a_detected_contact_and_the_reaction_lowers_its_peak():
    rows = [run(Scenario("wave", "hand", "fixed", 1.0, "default", p)) for p in ("monitor", "hold")]
    monitor, hold = rows
    assert monitor["contact"] and hold["contact"]
    assert monitor["detected"] and 0 <= monitor["latency"] < 0.1
    assert hold["peak_force"] < monitor["peak_force"]
    assert hold["reaction_latency"] is not None and hold["reaction_latency"] <= 0.008 + 1e-9
    summary = summarise(rows)
    assert {s["policy"] for s in summary} == {"monitor", "hold"}
    assert all(s["recall"] == 1.0 for s in summary)
    text = report(rows, summary, 1.0)
    assert "| default | hold | 1 | 0 | 1.00 |" in text


def test_a_stand_in_inside_the_arm_is_not_clear_and_does_not_stop_the_campaign():
    import numpy as np

    from bench.quality_obstacles import _clear_at_start
    from sim import SimConfig, Simulator

    s = Simulator(SimConfig())
    elbow = s.data.xpos[s.model.body("r_arm_el_y_link").id].copy()
    # Deep inside a link: the simulator refuses the placement; the campaign moves on.
    assert not _clear_at_start("box", (0.25, 0.3, 0.3), elbow)
    assert _clear_at_start("sphere", (0.08,), elbow + np.array([1.0, 0.0, 0.0]))
