"""`jointguard calibrate`: fitted thresholds in a settings file that the monitor takes."""

import argparse
import dataclasses

import numpy as np

from app.calibrate import (
    CalibrationConfig,
    add_calibrate_arguments,
    calibrate,
    run_calibrate,
    simulate_run,
)
from app.settings import load_settings
from detector import DetectorConfig, detect
from sim import robot


def _args(*argv):
    p = argparse.ArgumentParser()
    add_calibrate_arguments(p)
    return p.parse_args(list(argv))


def test_calibrate_writes_settings_that_keep_a_held_out_run_quiet(tmp_path, capsys):
    out = tmp_path / "residual.toml"
    argv = ["--out", str(out), "--seeds", "1", "--motions", "idle,wave,teleop"]
    assert run_calibrate(_args(*argv, "--seconds", "3", "--teleop-seconds", "4")) == 0
    assert "wrote" in capsys.readouterr().out
    settings = load_settings(out)
    cfg = DetectorConfig(**settings.detector)
    assert cfg.mode == "residual" and len(cfg.residual_threshold) == 29
    assert min(cfg.residual_threshold) >= 0.1  # the floor
    # The servo gate is fitted: the law's gains come out near the servo classes' own.
    assert cfg.residual_median == 1 and cfg.residual_gate is not None
    kp = np.array(cfg.residual_servo_kp)
    nominal = np.array([j.servo_class.kp for j in robot.JOINTS])
    assert np.abs(kp / nominal - 1).max() < 0.1
    # Held out: another seed, contact-free waving.
    run = simulate_run("wave", seed=42, seconds=3.0)
    series = detect(
        run["q"],
        run["qd"],
        run["tau"],
        run["q_des"],
        cfg,
        momentum=run["momentum"],
        beta=run["beta"],
    )
    assert not series.collision[125:].any()
    assert np.abs(series.residual[125:]).max() > 0  # the residual did run
    # The same thresholds at a tenth: the moving arm's model error shows (the test can fail).
    tight = cfg.replace(residual_margin=0.1)
    loud = detect(
        run["q"],
        run["qd"],
        run["tau"],
        run["q_des"],
        tight,
        momentum=run["momentum"],
        beta=run["beta"],
    )
    assert loud.collision[125:].any()


def test_calibrate_refuses_bad_options(tmp_path, capsys):
    out = tmp_path / "x.toml"
    assert run_calibrate(_args("--out", str(out), "--motions", "moonwalk")) == 2
    assert "unknown motion 'moonwalk'" in capsys.readouterr().err
    assert run_calibrate(_args("--out", str(out), "--median", "4")) == 2
    assert "residual_median must be an odd" in capsys.readouterr().err
    assert run_calibrate(_args("--out", str(out), "--seconds", "0")) == 2
    assert run_calibrate(_args("--out", str(out), "--seeds", "1,x")) == 2
    assert "seeds must be integers" in capsys.readouterr().err
    assert run_calibrate(_args("--out", str(out), "--seeds", "1,,2")) == 2
    assert "empty item" in capsys.readouterr().err
    assert run_calibrate(_args("--out", str(out), "--motions", "teleop,teleop")) == 2
    assert "given twice" in capsys.readouterr().err
    assert run_calibrate(_args("--out", str(out), "--torque", "servo", "--no-gate")) == 2
    assert "needs the servo gate" in capsys.readouterr().err
    assert not out.exists()
    # An output it could not write is refused before minutes of simulation, and no
    # directory is made but the default's (configs/).
    deep = tmp_path / "a" / "b" / "x.toml"
    assert run_calibrate(_args("--out", str(deep))) == 2
    assert "no such directory" in capsys.readouterr().err and not (tmp_path / "a").exists()
    assert run_calibrate(_args("--out", str(tmp_path))) == 2
    assert "is a directory" in capsys.readouterr().err


def test_calibrate_on_the_servo_law_fits_a_quieter_residual_and_writes_it(tmp_path, capsys):
    base = CalibrationConfig(
        seeds=(1,), motions=("idle", "wave", "teleop"), seconds=3.0, teleop_seconds=4.0
    )
    reading = calibrate(base)
    servo = calibrate(dataclasses.replace(base, torque="servo"))
    # The same runs: the law's torque has no current quantum, so the contact-free residual
    # is smaller on most joints (a no-op option would give equal numbers).
    assert (servo.max_abs < reading.max_abs).mean() > 0.8
    assert np.median(servo.max_abs) < 0.9 * np.median(reading.max_abs)
    out = tmp_path / "servo.toml"
    argv = ["--out", str(out), "--seeds", "1", "--motions", "idle,wave", "--torque", "servo"]
    assert run_calibrate(_args(*argv, "--seconds", "3")) == 0
    cfg = DetectorConfig(**load_settings(out).detector)
    assert cfg.residual_torque == "servo" and cfg.residual_gate is not None
    run = simulate_run("wave", seed=42, seconds=3.0)
    kw = {"momentum": run["momentum"], "beta": run["beta"]}
    quiet = detect(run["q"], run["qd"], run["tau"], run["q_des"], cfg, **kw)
    assert not quiet.collision[125:].any()
    on_reading = detect(
        run["q"], run["qd"], run["tau"], run["q_des"], cfg.replace(residual_torque="reading"), **kw
    )
    assert not np.array_equal(quiet.residual, on_reading.residual)  # the option is live
