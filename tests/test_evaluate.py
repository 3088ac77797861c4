"""`jointguard evaluate`: our recordings and robot bags, events, scores, exit codes, JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest
from polling import wait_for
from replay_helpers import sim_recording, sim_run, write_robotis_bag

from app.cli import main
from app.evaluate import _events, evaluate_recording, score_recording
from app.session import Session
from app.settings import AppSettings
from detector import DetectorConfig, EventTracker, detect


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A session recorded by the recorder (one hard hit), a ROBOTIS bag, a broken file."""
    d = tmp_path_factory.mktemp("evaluate")
    with Session(AppSettings(fast=True, policy="monitor", record_dir=d)) as live:
        live.start_recording(sender="test")
        t0 = live.t
        wait_for(lambda: live.t > t0 + 0.6, timeout=30)
        live.hit("r_arm_wr_p_link", intensity="hard", sender="test")
        wait_for(lambda: live.t > t0 + 2.0, timeout=60)
        live.stop_recording(sender="test")
    (ours,) = d.glob("*.mcap")
    bag = write_robotis_bag(d / "robotis.bag", sim_run(cycles=300))
    broken = d / "broken.mcap"
    broken.write_bytes(b"\x89MCAP0\r\n" + b"not really" * 50)
    return {"ours": ours, "bag": bag, "broken": broken, "dir": d}


def test_json_report_with_an_unreadable_file_among_good_ones(files, tmp_path, capsys):
    out = tmp_path / "report.json"
    argv = ["evaluate", str(files["ours"]), str(files["broken"]), str(files["bag"])]
    rc = main([*argv, "--json", str(out)])
    assert rc == 2
    err = capsys.readouterr().err
    assert str(files["broken"]) in err
    doc = json.loads(out.read_text())
    assert doc["version"] == 1 and doc["failed"] == 1
    ours, broken, bag = doc["files"]
    assert broken == {"file": str(files["broken"]), "ok": False, "error": broken["error"]}
    assert str(files["broken"]) in broken["error"]
    assert ours["ok"] and bag["ok"] and bag["format"] == "ros1"

    # Ours: the hit is found and scored on the recording's clock.
    event = ours["events"][0]
    assert event["joints"] and all({"id", "name", "t_first"} <= set(j) for j in event["joints"])
    score = ours["score"]
    assert score["hits"] == 1 and score["recall"] == 1.0
    (hit,) = score["per_hit"]
    assert 0 <= hit["latency"] <= 0.1 and 13 in hit["flagged"]
    assert hit["t_contact"] <= event["t_start"] <= hit["t_contact"] + 0.1
    assert ours["settings"]["floor"][0] > 0  # the recorded (calibrated) settings were used
    rec = ours["recorded"]
    assert rec["flagged_cycles"] > 0 and rec["identical"] and rec["cycles_differing"] == 0
    # From the fresh detector's readiness on the recorded blocks and its residual's warm-up.
    cfg = DetectorConfig(**ours["settings"])
    warm = max(cfg.window, cfg.adaptive_cycles + cfg.adaptive_guard_cycles)
    assert warm <= rec["compared_from_cycle"] < warm + cfg.window


def test_all_readable_exits_0_and_prints_events(files, capsys):
    assert main(["evaluate", str(files["bag"])]) == 0
    out = capsys.readouterr().out
    assert str(files["bag"]) in out and "event(s)" in out


def test_config_file_overrides_the_recorded_settings(files, tmp_path):
    cfg = tmp_path / "w30.toml"
    cfg.write_text("[detector]\nwindow = 30\n[events]\nquiet = 0.5\n")
    out = tmp_path / "r.json"
    assert main(["evaluate", str(files["ours"]), "--config", str(cfg), "--json", str(out)]) == 0
    (report,) = json.loads(out.read_text())["files"]
    assert report["settings"]["window"] == 30
    assert report["settings"]["floor"][0] > 0  # the rest still the recorded settings
    assert report["recorded"]["flagged_cycles"] > 0 and report["score"]["hits"] == 1


def test_a_bad_config_file_exits_2_naming_it(files, tmp_path, capsys):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[detector]\nwindow = 2\n")
    assert main(["evaluate", str(files["bag"]), "--config", str(cfg)]) == 2
    assert "window" in capsys.readouterr().err


def test_progress_bar_on_request(files, capsys):
    assert main(["evaluate", str(files["bag"]), "--progress"]) == 0
    err = capsys.readouterr().err
    assert "100%" in err and "#" in err


def test_events_match_an_event_tracker_fed_every_cycle():
    rec = sim_recording(sim_run(cycles=500, hits=((1.2, "r_arm_wr_p_link"), (2.6, "head_p_link"))))
    series = detect(rec.q, rec.qd, rec.tau, rec.q_des, DetectorConfig(**rec.settings))
    for quiet in (0.0, 0.05, 0.3):
        fast = _events(rec, series, {"quiet": quiet})
        tracker = EventTracker(joint_ids=rec.joint_ids)
        tracker.cfg = type(tracker.cfg)(quiet=quiet)
        for k in range(rec.n_cycles):
            tracker.update(float(rec.t[k]), series.collision[k], series.conditions[k])
        slow = [e.to_dict() for e in tracker.events]
        for e in fast:
            for j in e["joints"]:
                j.pop("name")
        assert fast == slow and slow


def test_score_recording_uses_the_campaign_metrics():
    rec = sim_recording(sim_run(cycles=500, hits=((1.2, "r_arm_wr_p_link"), (2.6, "head_p_link"))))
    flags = rec.flags.copy()
    s = score_recording(rec, flags)
    assert s["hits"] == 2 and s["detected"] == 2 and s["recall"] == 1.0
    # With no flags at all nothing is detected and nothing is a false alarm.
    none = score_recording(rec, np.zeros_like(flags))
    assert none["detected"] == 0 and none["recall"] == 0.0 and none["false_alarms"] == 0
    # A flag far from any hit is a false alarm.
    flags[50, 0] = True
    assert score_recording(rec, flags)["false_alarms"] == 1
    # A hit before a fresh detector's window is filled cannot be flagged: not scored (a
    # recording started just before a hit was reported as a miss).
    k1 = int(np.searchsorted(rec.t, rec.hits[0]["t_contact"]))
    early = score_recording(rec, rec.flags, ready_from=k1 + 1)
    assert early["hits"] == 1 and early["before_ready"] == 1 and early["recall"] == 1.0
    assert early["missed_mallets"] == 0


def test_evaluate_recording_reproduces_recorded_flags_with_recorded_settings():
    rec = sim_recording(sim_run(cycles=500))
    report = evaluate_recording(rec)
    assert report["recorded"]["identical"] is True
    assert report["recorded"]["flagged_cycles"] == report["flagged_cycles"] > 0


def test_the_residual_mode_evaluates_a_recording_of_the_simulated_robot(files, tmp_path):
    out = tmp_path / "residual.json"
    argv = ["evaluate", str(files["ours"]), "--config", "configs/residual.toml"]
    assert main([*argv, "--json", str(out)]) == 0
    (report,) = json.loads(out.read_text())["files"]
    assert report["settings"]["mode"] != "conditions"
    assert report["score"]["hits"] == 1 and report["score"]["recall"] == 1.0
    # A THORMANG3 bag has the model too; a robot that is not ours has none: refused.
    assert main(["evaluate", str(files["bag"]), "--config", "configs/residual.toml"]) == 0
    from types import SimpleNamespace

    from app.evaluate import _residual_terms

    other = SimpleNamespace(joint_ids=[1, 2], metadata={})
    with pytest.raises(ValueError, match="not the simulated THORMANG3"):
        _residual_terms(other, DetectorConfig(mode="residual", residual_threshold=(1.0, 1.0)))


@pytest.mark.parametrize("where", ["missing_dir", "a_directory"])
def test_a_bad_report_path_is_refused_before_any_work(files, tmp_path, capsys, where):
    out = tmp_path / "nowhere" / "x.json" if where == "missing_dir" else tmp_path
    assert main(["evaluate", str(files["ours"]), "--json", str(out)]) == 2
    err = capsys.readouterr()
    assert str(out) in err.err and "Traceback" not in err.err
    assert "cycles" not in err.out  # refused before evaluating anything
    assert list(tmp_path.iterdir()) == []  # no stray temporary file
