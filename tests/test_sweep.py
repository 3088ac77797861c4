"""`jointguard simulate` and `jointguard sweep` on the local process pool: a generated
archive, metrics that agree with `evaluate`, identical results for 1 and 2 workers, a
killed worker, a refused grid, an unreadable recording."""

from __future__ import annotations

import itertools
import json
import multiprocessing
import os
import signal

import numpy as np
import pytest

from app.cli import main
from app.evaluate import hit_truths, score_recording
from app.settings import load_settings
from app.sweep import find_recordings, make_tasks
from app.sweep_engine import run_local
from app.sweep_grid import config_of, load_grid
from detector import DetectorConfig
from recordings import read_recording
from sim import INTENSITIES

GRID = """
[sweep]
base = "simulator"
min_recall = 0.5
chunk = 2
[grid]
scale = [[1.5, 1.5, 1.5], [4, 4, 4]]
fusion = ["majority", "all"]
[events]
quiet = 0.3
"""


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    """Two 12 s recordings with hits and one 8 s recording without, from `simulate`."""
    d = tmp_path_factory.mktemp("archive")
    labelled, free = d / "labelled", d / "free"
    argv = ["simulate", "--minutes", "0.4", "--file-minutes", "0.2", "--hits-per-minute", "15"]
    assert main([*argv, "--seed", "4", str(labelled)]) == 0
    argv = ["simulate", "--minutes", "0.13", "--hits-per-minute", "0", "--seed", "5", str(free)]
    assert main(argv) == 0
    grid = d / "grid.toml"
    grid.write_text(GRID)
    return {"dir": d, "labelled": labelled, "free": free, "grid": grid}


def _sweep(archive, tmp_path, *extra, more=()):
    out = tmp_path / "out.json"
    inputs = [str(archive["labelled"]), str(archive["free"]), *map(str, more)]
    argv = ["sweep", *inputs, "--grid", str(archive["grid"])]
    rc = main([*argv, "--json", str(out), *extra])
    return rc, json.loads(out.read_text()) if out.exists() else None


@pytest.fixture(scope="module")
def two_workers(archive, tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep2")
    rc, doc = _sweep(archive, d, "--workers", "2", "--report", str(d / "report"))
    return rc, doc, d / "report"


def test_simulate_writes_recordings_with_ground_truth(archive):
    files = sorted(archive["labelled"].glob("*.mcap"))
    assert [f.name for f in files] == ["sim-s4-0000.mcap", "sim-s4-0001.mcap"]
    hits = 0
    for f in files:
        rec = read_recording(f)
        assert rec.complete and rec.robot == "THORMANG3"
        assert 12.0 - 1e-9 <= rec.n_cycles * 0.008 < 12.5  # the whole plan, and a little
        assert np.allclose(np.diff(rec.t), 0.008)  # no cycle dropped
        assert rec.flags is not None and rec.settings["condition1"] == "tracking"
        truths = hit_truths(rec)
        assert all(t.intensity in INTENSITIES and 0 < t.t_contact < 12 for t in truths)
        assert all(b.t_contact - a.t_contact >= 1.4 for a, b in itertools.pairwise(truths))
        assert {o["kind"] for o in rec.operator} >= {"recording", "motion", "hit"}
        hits += len(truths)
    assert hits >= 2
    (free,) = archive["free"].glob("*.mcap")
    assert not read_recording(free).hits


def test_sweep_reports_the_campaign_metrics_as_evaluate_scores_them(archive, two_workers):
    rc, doc, _ = two_workers
    assert rc == 0 and doc["failed"] == 0 and doc["run"]["workers"] == 2
    assert [r["labelled"] for r in doc["recordings"]] == [True, True, False]
    assert len(doc["settings"]) == 4 and doc["run"]["tasks"] == 3 * 2
    recs = [read_recording(r["file"]) for r in doc["recordings"]]
    for row in doc["settings"]:
        cfg = config_of(row["config"], 0.008)
        scores = [score_recording(r, _flags(r, cfg), ready_from=cfg.window) for r in recs[:2]]
        assert row["hits"] == sum(s["hits"] for s in scores) > 0
        assert row["detected"] == sum(s["detected"] for s in scores)
        assert row["false_alarms"] == sum(s["false_alarms"] for s in scores)
        assert set(row["recall_by_intensity"]) <= set(INTENSITIES)
        assert row["unlabelled_hours"] == pytest.approx(recs[2].duration / 3600, rel=0.01)
        assert row["flags_per_hour"] is not None and row["flags_per_hour"] >= 0
    # The stricter fusion and larger margin cannot detect more.
    by = {(tuple(r["swept"]["scale"]), r["swept"]["fusion"]): r for r in doc["settings"]}
    assert by[((4, 4, 4), "all")]["detected"] <= by[((1.5, 1.5, 1.5), "majority")]["detected"]


def _flags(rec, cfg):
    from app.evaluate import detect_recording

    return detect_recording(rec, cfg).collision


def test_report_front_and_best_settings_file_serve_takes(archive, two_workers):
    _, doc, report = two_workers
    rows = doc["settings"]
    for r in rows:  # the front: nothing else both fewer false alarms and more recall
        dominated = any(
            o["false_alarms_per_hour"] <= r["false_alarms_per_hour"]
            and o["recall"] >= r["recall"]
            and (o["false_alarms_per_hour"], o["recall"])
            != (r["false_alarms_per_hour"], r["recall"])
            for o in rows
        )
        assert r["pareto"] == (not dominated)
    best = rows[doc["best"]["index"]]
    assert best["pareto"] and best["recall"] >= 0.5
    assert all(
        r["false_alarms_per_hour"] >= best["false_alarms_per_hour"]
        for r in rows
        if r["recall"] >= 0.5
    )
    text = (report / "report.md").read_text()
    assert "| # | scale | fusion | recall" in text and "**best**" in text
    assert text.count("\n| ") == 1 + len(rows)
    settings = load_settings(report / "best.toml", env={})
    assert DetectorConfig(**settings.detector) == config_of(best["config"], 0.008)
    assert settings.events == {"quiet": 0.3}
    png = report / "pareto.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_without_matplotlib_the_plot_is_skipped_with_a_message(
    archive, two_workers, tmp_path, monkeypatch, capsys
):
    import sys

    from app.sweep import write_report

    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import fails as if not installed
    write_report(load_grid(archive["grid"]), two_workers[1], tmp_path)
    assert "matplotlib is not installed" in capsys.readouterr().err
    assert not (tmp_path / "pareto.png").exists()
    assert (tmp_path / "report.md").exists() and (tmp_path / "best.toml").exists()


def test_one_worker_gives_the_same_results_bit_for_bit(archive, two_workers, tmp_path):
    rc, doc = _sweep(archive, tmp_path, "--workers", "1", "--chunk", "3")
    assert rc == 0 and doc["run"]["tasks"] == 3 * 2
    assert doc["settings"] == two_workers[1]["settings"]
    assert doc["recordings"] == two_workers[1]["recordings"]


def test_a_worker_killed_mid_sweep_costs_only_a_rerun(archive, two_workers):
    grid = load_grid(archive["grid"])
    paths = find_recordings([archive["labelled"], archive["free"]])
    tasks = make_tasks(grid, paths, 1)
    killed = []

    def kill_one(result):
        if not killed:
            victims = [p for p in multiprocessing.active_children() if p.pid]
            os.kill(victims[0].pid, signal.SIGKILL)
            killed.append(victims[0].pid)

    results, resubmitted = run_local(tasks, 2, kill_one)
    assert killed and resubmitted >= 1
    assert sorted(r.task_id for r in results) == [t.task_id for t in tasks]
    assert all(r.ok for r in results)
    from app.sweep import build_document

    doc = build_document(grid, paths, results)
    assert json.loads(json.dumps(doc["settings"])) == two_workers[1]["settings"]


@pytest.mark.skipif(
    multiprocessing.get_start_method() != "fork", reason="the patch reaches forked workers only"
)
def test_a_task_that_raises_is_retried_then_reported(archive, tmp_path, monkeypatch):
    import app.sweep_task as st

    real, marks = st._run, tmp_path / "marks"
    marks.mkdir()

    def flaky(task):  # fails the first two runs of task 0 (in whichever worker runs it)
        if task.task_id == 0 and len(list(marks.iterdir())) < 2:
            (marks / f"{os.getpid()}-{len(list(marks.iterdir()))}").touch()
            raise RuntimeError("a transient failure")
        return real(task)

    monkeypatch.setattr(st, "_run", flaky)
    grid = load_grid(archive["grid"])
    paths = find_recordings([archive["labelled"]])[:1]
    results, resubmitted = run_local(make_tasks(grid, paths, 4), 1, lambda r: None)
    assert [r.ok for r in results] == [True] and resubmitted == 2
    assert len(list(marks.iterdir())) == 2

    monkeypatch.setattr(st, "_run", lambda task: 1 / 0)  # fails every time: reported
    results, _ = run_local(make_tasks(grid, paths, 4), 1, lambda r: None)
    (res,) = results
    assert not res.ok and "ZeroDivisionError" in res.error and paths[0] in res.error


@pytest.mark.parametrize(
    ("grid", "named"),
    [
        ("[grid]\nwindow = [20, 300]\n", ["window = 300", "between 3 and 250"]),
        ("[grid]\nwindw = [20]\n", ["windw", "unknown"]),
        ("[grid]\nfusion = ['majority', 'some']\n", ["fusion = 'some'", "one of"]),
        ("[grid]\nwindow = [10, 20]\nhampel_window = [9, 11]\n", ["combination 1", "window"]),
        ("[detector]\nmode = 'residual'\n[grid]\nwindow = [20]\n", ["[detector]", "threshold"]),
    ],
)
def test_an_invalid_grid_is_refused_before_any_work(archive, tmp_path, capsys, grid, named):
    path = tmp_path / "bad.toml"
    path.write_text(grid)
    out = tmp_path / "o.json"
    argv = ["sweep", str(tmp_path / "no-such.mcap"), "--grid", str(path), "--json", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "nothing was run" in err
    assert all(n in err for n in named), err
    assert "no-such.mcap" not in err and not out.exists()


def test_the_simulator_base_is_what_serve_runs_on_the_simulator(tmp_path):
    """Residual included: a sweep's best.toml on this base must not downgrade the monitor."""
    from sim.robot import detector_calibration

    grid = tmp_path / "g.toml"
    grid.write_text('[sweep]\nbase = "simulator"\n[grid]\nresidual_margin = [1.0, 1.2]\n')
    (first, _) = load_grid(grid).settings
    live = DetectorConfig().replace(**detector_calibration(residual=True))
    assert first.config == {k: v for k, v in live.to_dict().items() if k != "dt"}
    assert first.config["mode"] == "either" and first.config["residual_threshold"]


def test_values_valid_only_together_make_a_valid_grid(tmp_path):
    """Combinations are judged, not each value on the base's other settings: window 5 is
    invalid with the base's hampel_window 9, but every combination here is valid."""
    grid = tmp_path / "g.toml"
    grid.write_text("[grid]\nwindow = [5, 8]\nhampel_window = [3, 5]\n")
    g = load_grid(grid)
    got = [(s.swept["window"], s.swept["hampel_window"]) for s in g.settings]
    assert got == [(5, 3), (5, 5), (8, 3), (8, 5)]


def test_a_grid_can_start_from_a_settings_file(tmp_path):
    from pathlib import Path

    residual = Path(__file__).resolve().parent.parent / "configs" / "residual.toml"
    grid = tmp_path / "g.toml"
    grid.write_text(f'[sweep]\nsettings = "{residual}"\n[grid]\nresidual_margin = [1.0, 2.0]\n')
    g = load_grid(grid)
    fitted = load_settings(residual, env={}).detector
    for s, margin in zip(g.settings, (1.0, 2.0)):
        assert s.config["mode"] == fitted["mode"] and s.config["residual_margin"] == margin
        assert s.config["residual_threshold"] == list(fitted["residual_threshold"])
    grid.write_text('[sweep]\nsettings = "missing.toml"\n[grid]\nwindow = [20]\n')
    with pytest.raises(ValueError, match=r"missing\.toml"):
        load_grid(grid)


def test_the_automatic_chunk_keeps_every_worker_busy_with_few_reads():
    from app.sweep_grid import auto_chunk

    assert auto_chunk(8, 4, 1) == 8  # 4 tasks: each recording read once
    assert auto_chunk(8, 4, 2) == 4  # 8 tasks for 2 workers
    assert auto_chunk(100, 1, 2) == 13  # one recording: 8 tasks of <= 13 settings
    assert auto_chunk(1000, 1000, 2) == 32  # capped: a retry costs at most 32 settings
    assert auto_chunk(1, 10, 8) == 1


def test_an_unreadable_recording_is_named_and_the_rest_is_reported(
    archive, two_workers, tmp_path, capsys
):
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(b"\x89MCAP0\r\n" + b"not really" * 50)
    rc, doc = _sweep(archive, tmp_path, "--workers", "2", "--report", str(tmp_path), more=[broken])
    assert rc == 2
    assert str(broken) in capsys.readouterr().err
    assert doc["failed"] == 1
    (bad,) = [r for r in doc["recordings"] if not r["ok"]]
    assert bad["file"] == str(broken) and str(broken) in bad["error"]
    assert doc["settings"] == two_workers[1]["settings"]  # the rest, exactly as without it
    assert "FAILED" in (tmp_path / "report.md").read_text()


def test_progress_shows_tasks_rate_and_eta(archive, tmp_path, capsys):
    rc, _ = _sweep(archive, tmp_path, "--workers", "1", "--chunk", "4", "--progress")
    err = capsys.readouterr().err
    assert rc == 0 and "sweep: 3/3 tasks (100%)" in err
    assert "tasks/s" in err and "recording-h × settings/min" in err and "ETA" in err


def test_a_cluster_address_dask_does_not_know_is_refused(archive, tmp_path, capsys):
    rc, doc = _sweep(archive, tmp_path, "--cluster", "ray://127.0.0.1:10001")
    assert rc == 2 and doc is None
    assert "ray://127.0.0.1:10001" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("option", "value"), [("--hits-per-minute", "100"), ("--minutes", "0"), ("--minutes", "nan")]
)
def test_simulate_refuses_bad_options(tmp_path, capsys, option, value):
    argv = ["simulate", "--minutes", "1", str(tmp_path / "out"), option, value]
    assert main(argv) == 2
    assert option in capsys.readouterr().err and not (tmp_path / "out").exists()


def test_recordings_given_as_urls_are_read_by_the_workers(archive, two_workers, tmp_path, capsys):
    pytest.importorskip("fsspec")
    first = sorted(archive["labelled"].glob("*.mcap"))[0]
    url, missing = first.resolve().as_uri(), (tmp_path / "gone.mcap").resolve().as_uri()
    out = tmp_path / "u.json"
    argv = ["sweep", url, missing, "--grid", str(archive["grid"]), "--json", str(out)]
    assert main([*argv, "--workers", "1"]) == 2
    assert missing in capsys.readouterr().err
    doc = json.loads(out.read_text())
    ok, gone = doc["recordings"]
    assert ok["file"] == url and ok["ok"] and not gone["ok"] and missing in gone["error"]
    assert ok["cycles"] == two_workers[1]["recordings"][0]["cycles"]
    # The same scores as the file read by path (one recording: compare its hits counts).
    grid = load_grid(archive["grid"])
    results, _ = run_local(make_tasks(grid, [str(first)], 4), 1, lambda r: None)
    from app.sweep import build_document

    by_path = build_document(grid, [url], results)["settings"]
    assert json.loads(json.dumps(by_path)) == doc["settings"]


# -- Dask (the optional cluster engine) ---------------------------------------------------------


@pytest.fixture(scope="module")
def cluster():
    """A Dask LocalCluster of two worker processes (each under a nanny that restarts it)."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2,
        processes=True,
        threads_per_worker=1,
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=40,
    ) as c:
        yield c


def test_a_local_dask_cluster_gives_the_pool_results(archive, two_workers, cluster, tmp_path):
    rc, doc = _sweep(archive, tmp_path, "--cluster", cluster.scheduler_address)
    assert rc == 0 and doc["run"]["engine"] == "dask" and doc["run"]["workers"] == 2
    assert doc["settings"] == two_workers[1]["settings"]
    assert doc["recordings"] == two_workers[1]["recordings"]


def test_a_dask_worker_killed_mid_sweep_is_replaced_and_its_tasks_rerun(
    archive, two_workers, cluster
):
    from distributed import Client

    from app.sweep import build_document
    from app.sweep_engine import run_dask

    grid = load_grid(archive["grid"])
    paths = find_recordings([archive["labelled"], archive["free"]])
    tasks = make_tasks(grid, paths, 1)
    killed = []
    with Client(cluster.scheduler_address) as client:
        client.wait_for_workers(2, timeout=60)
        pids = client.run(os.getpid)  # worker address → its process
        before = set(pids)

        def kill_one(result):
            if not killed:
                pid = sorted(pids.values())[0]
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)

        results, _ = run_dask(tasks, cluster.scheduler_address, kill_one, client=client)
        client.wait_for_workers(2, timeout=60)
        after = set(client.scheduler_info()["workers"])
    assert killed and after != before  # a worker really died (its nanny started another)
    assert sorted(r.task_id for r in results) == [t.task_id for t in tasks]
    assert all(r.ok for r in results)
    doc = build_document(grid, paths, results)
    assert json.loads(json.dumps(doc["settings"])) == two_workers[1]["settings"]


def test_a_missing_input_or_output_is_refused_before_any_work(archive, tmp_path, capsys):
    grid = str(archive["grid"])
    gone = tmp_path / "nosuchdir"
    assert main(["sweep", str(gone), "--grid", grid]) == 2
    err = capsys.readouterr().err
    assert f"no such file or directory: {gone}" in err and "nothing was run" in err
    assert main(["sweep", str(archive["free"]), "--grid", grid, "--json", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err
