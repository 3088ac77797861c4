"""The simulator's shipped default (the campaign's winner, `mode = "either"`), the joints'
end stops beyond the servo limits, and replays of recordings made with the residual."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from app.session import Session
from app.settings import AppSettings
from detector import DetectorConfig
from recordings.recording import Recording
from recordings.replay import ReplaySource
from sim import SimConfig, Simulator, robot
from sim.robot import detector_calibration


@pytest.mark.parametrize("mounted", [True, False])
def test_the_shipped_default_is_either_with_per_joint_residual_thresholds(mounted):
    full = DetectorConfig(**detector_calibration(mounted, residual=True))
    assert full.mode == "either" and full.uses_residual
    thr = np.asarray(full.residual_threshold)
    assert thr.shape == (len(robot.JOINTS),) and (thr >= 0.1).all()
    assert full.residual_torque == "servo" and full.residual_gate is not None
    signals = DetectorConfig(**detector_calibration(mounted))
    assert signals.mode == "conditions" and not signals.uses_residual
    # the signal part is exactly the conditions half of the fused setting
    assert full.replace(mode="conditions", **_residual_defaults()) == signals
    assert signals.condition1 == "tracking" and signals.update == "sliding"
    assert signals.grace > 0 and signals.grace_trigger == "jerk+start"
    assert signals.floor[2] == pytest.approx(robot.TORQUE_STEP_FLOOR)


def _residual_defaults() -> dict:
    d = DetectorConfig()
    return {f: getattr(d, f) for f in d.to_dict() if f.startswith("residual_")}


def test_standing_and_mounted_residuals_are_calibrated_apart():
    a = np.asarray(detector_calibration(True, residual=True)["residual_threshold"])
    b = np.asarray(detector_calibration(False, residual=True)["residual_threshold"])
    assert not np.allclose(a, b)


def test_the_live_simulator_runs_the_shipped_default_and_flags_a_hit():
    with Session(AppSettings(fast=True, seed=5, policy="monitor")) as s:
        cfg = s.config()
        assert cfg["mode"] == "either"
        assert cfg["residual_threshold"] == list(
            detector_calibration(True, residual=True)["residual_threshold"]
        )
        _wait(s, 1.0)
        s.hit("r_arm_wr_p_link", intensity="hard", sender="test")
        _wait(s, s.t + 1.0)
        events = s.events()
        assert any(e["hit_id"] is not None for e in events), events


def _wait(s: Session, t: float, timeout: float = 60.0) -> None:
    from polling import wait_for

    wait_for(lambda: s.t >= t, timeout=timeout)


def test_a_target_at_a_servo_limit_does_not_drive_the_joint_into_its_end_stop():
    s = Simulator(SimConfig(seed=2))
    j = robot.joint_by_name("head_p")
    s.set_targets({"head_p": j.upper})
    limit_rows = []
    col = robot.JOINT_IDS.index(j.id)
    q_max = -np.inf
    for _ in range(300):  # 2.4 s: there and settled
        x = s.step()
        q_max = max(q_max, float(x.q[col]))
        types = s.data.efc_type[: s.data.nefc]
        limit_rows.append(int(np.sum(types == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT)))
    assert q_max == pytest.approx(j.upper, abs=0.01)  # it got there
    assert max(limit_rows) == 0  # and never touched the stop
    m = s.model
    jid = m.joint("head_p").id
    assert m.jnt_range[jid][1] > j.upper  # the stop lies beyond the servo's limit


def _recording(mounted: bool, settings: dict) -> Recording:
    n = len(robot.JOINTS)
    t = np.arange(40) * 0.008
    z = np.zeros((t.size, n))
    from recordings.recording import RecordedJoint

    joints = tuple(RecordedJoint(j.id, j.name, j.link, j.servo) for j in robot.JOINTS)
    return Recording(
        path="memory",
        robot="THORMANG3",
        joints=joints,
        t=t,
        q=z,
        qd=z,
        tau=z,
        q_des=z,
        settings=settings,
        metadata={"sim": {"mounted": mounted}},
    )


def test_a_replay_keeps_the_residual_only_where_it_can_compute_it():
    full = {
        k: list(v) if isinstance(v, tuple) else v
        for k, v in detector_calibration(True, residual=True).items()
    }
    mounted = ReplaySource(_recording(True, full))
    assert mounted.has_dynamics and mounted.detector_defaults["mode"] == "either"
    standing = ReplaySource(_recording(False, full))
    assert not standing.has_dynamics
    assert "mode" not in standing.detector_defaults
    assert not any(k.startswith("residual_") for k in standing.detector_defaults)
    with pytest.raises(ValueError, match="dynamic model"):
        standing.set_dynamics(True)
    mounted.set_dynamics(True)
    c = mounted.next_cycle()
    assert c is not None and c.momentum is not None and c.beta is not None
    assert np.isfinite(c.momentum).all()


def test_the_shipped_files_are_settings_files_serve_takes(tmp_path):
    """`bench.quality --ship` writes what `serve --config` reads back, field for field."""
    from app.settings import load_settings
    from bench.quality_ship import ship

    cfgs = {
        m: DetectorConfig(**detector_calibration(m == "mounted", residual=True))
        for m in ("mounted", "standing")
    }
    paths = ship("either", cfgs, out=tmp_path)
    assert sorted(p.name for p in paths) == ["detector-mounted.toml", "detector-standing.toml"]
    for mount, cfg in cfgs.items():
        settings = load_settings(tmp_path / f"detector-{mount}.toml", env={})
        assert DetectorConfig(**settings.detector) == cfg


def test_a_motion_switch_under_hold_raises_nothing_and_cannot_feed_itself():
    """Squat, then idle (the legs return at the command smoother's limits) under `hold`:
    with leg thresholds calibrated without motion switches the knee's residual flagged,
    and each resume after the 1 s hold flagged again (15 events in 15 s)."""
    with Session(AppSettings(fast=True, seed=7, policy="hold")) as s:
        _wait(s, 5.0)
        s.set_motion("squat", sender="test")
        _wait(s, 35.0)
        s.set_motion("idle", sender="test")
        _wait(s, 50.0)
        assert s.events() == []
