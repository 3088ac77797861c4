"""`serve --rate HZ` (app/rate.py, app/cli.py): validated, and the session then runs the
simulator and the sliding detector at that rate."""

import time

import pytest

from app.cli import main
from app.rate import control_dt_for_rate
from app.session import Session
from app.settings import AppSettings


@pytest.mark.parametrize(("hz", "dt"), [(1000, 0.001), (500, 0.002), (125, 0.008), (10, 0.1)])
def test_rates_give_whole_physics_steps(hz, dt):
    assert control_dt_for_rate(hz, 0.001) == pytest.approx(dt, abs=1e-12)


@pytest.mark.parametrize(
    ("hz", "message"),
    [
        (
            300,
            r"not a whole number of 1 ms physics steps per cycle; nearest rates: 250, "
            r"333\.333, 500 Hz",
        ),
        (2000, "must be from 10 to 1000 Hz"),
        (5, "must be from 10 to 1000 Hz"),
        (float("nan"), "must be a number of Hz"),
        (True, "must be a number of Hz"),
    ],
)
def test_bad_rates_are_refused_by_name(hz, message):
    with pytest.raises(ValueError, match=message):
        control_dt_for_rate(hz, 0.001)


def test_cli_refuses_a_bad_rate_and_rate_with_replay(capsys, tmp_path):
    with pytest.raises(SystemExit) as e:
        main(["serve", "--headless", "--rate", "300"])
    assert e.value.code == 2
    assert "jointguard serve: --rate 300 Hz is not a whole number" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["serve", "--rate", "1000", "--replay", str(tmp_path / "x.mcap")])
    assert e.value.code == 2
    assert "--rate is for the simulator" in capsys.readouterr().err


def test_session_at_1khz_runs_the_sliding_detector_at_1ms():
    settings = AppSettings(fast=True, headless=True, control_dt=control_dt_for_rate(1000, 0.001))
    with Session(settings) as s:
        deadline = time.monotonic() + 60
        while s.health()["cycles"] < 300 and time.monotonic() < deadline:
            time.sleep(0.05)
        health, cfg = s.health(), s.config()
    assert health["control_dt"] == 0.001
    assert health["cycles"] >= 300 and health["errors"] == 0
    assert cfg["dt"] == 0.001 and cfg["update"] == "sliding"
    assert cfg["grace"] == pytest.approx(0.15)  # the simulator's, in s at every rate


def test_motion_switches_at_1khz_raise_no_false_alarm():
    """At 1 kHz the grace stays the simulator's 0.15 s (150 cycles, past the 40 samples
    the detector holds): switching motions raised a residual false alarm 42-48 ms after
    each switch when the grace was cut to what the samples held (38 ms)."""
    settings = AppSettings(
        fast=True, headless=True, seed=4, control_dt=control_dt_for_rate(1000, 0.001)
    )
    with Session(settings) as s:

        def run_for(cycles: int) -> None:
            end = s.health()["cycles"] + cycles
            deadline = time.monotonic() + 120
            while s.health()["cycles"] < end and time.monotonic() < deadline:
                time.sleep(0.02)

        run_for(3000)  # start-up and the adaptive limit's history
        for motion in ("twist", "wave", "idle", "squat"):
            s.set_motion(motion)
            run_for(2000)
        events, health = s.events(), s.health()
    assert health["errors"] == 0
    assert events == [], [(e["t_start"], e["joints"]) for e in events]
