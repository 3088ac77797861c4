"""The simulator's compiled per-cycle arithmetic gives the numpy path's bits.

`sim._kernel_impl` (numba) against the pure-numpy reference: the motion smoother on random
goals (out of limits, jumps, resets, rest), the sensor model on random states (glitches
included), and whole simulator runs; and `Motion.block` against the motion's own call.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim import SimConfig, Simulator, _kernel
from sim import motions as M
from sim.sensors import SensorModel


def test_motion_block_rows_are_the_calls() -> None:
    ts = np.concatenate([np.linspace(-0.1, 1.2, 40), np.random.default_rng(0).uniform(0, 500, 60)])
    for name, motion in M.MOTION_FUNCS.items():
        block = motion.block(ts)
        assert block.shape == (len(ts), M.N)
        for t, row in zip(ts, block):
            assert np.array_equal(motion(float(t)), row), (name, t)


def _smoother_run(compiled: bool, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    sm = M.Smoother(M.DEFAULT, 0.008, compiled=compiled)
    assert sm.compiled is compiled
    wave = M.MOTION_FUNCS["squat"]
    out, goal = [], M.DEFAULT
    for k in range(3000):
        if k < 1000:
            goal = wave(k * 0.008)
        elif k % 97 == 0:  # jumps, some outside the limits
            goal = rng.uniform(M.LOWER - 0.3, M.UPPER + 0.3)
        if k % 331 == 0:
            sm.reset_goal_velocity()
        if k % 500 == 250:
            sm.v[3:7] = 0.0  # what a hold does
        out.append(np.concatenate([sm.update(goal), sm.v]))
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_smoother_kernel_matches_numpy(seed: int) -> None:
    pytest.importorskip("numba")
    a, b = _smoother_run(False, seed), _smoother_run(True, seed)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert np.ptp(np.array(a)[:, : M.N]) > 1.0  # it moved


def test_sensor_kernel_matches_numpy() -> None:
    pytest.importorskip("numba")
    cfg = SimConfig(glitch_rate=0.05)
    rng = np.random.default_rng(3)
    qpos, qvel, force = rng.normal(size=40), rng.normal(size=40) * 3, rng.normal(size=35) * 20
    idx = np.stack([rng.permutation(40)[:29], rng.permutation(40)[:29], np.arange(29)])
    models = [SensorModel(cfg, np.random.default_rng(7), compiled=c) for c in (False, True)]
    glitched = 0
    for _ in range(200):
        a, b = (m.read_state(qpos, qvel, force, idx) for m in models)
        assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
        assert np.array_equal(models[0].true, models[1].true)
        assert np.array_equal(models[0].true[0], qpos[idx[0]])
        glitched += int(np.any(np.abs(a[2] - force[:29]) > 1.0))
        qpos += 0.01
    assert glitched > 10  # the glitch branch ran


def _readings(monkeypatch: pytest.MonkeyPatch, kernel: str, mounted: bool) -> np.ndarray:
    monkeypatch.setattr(_kernel, "DEFAULT", _kernel.load(kernel))
    s = Simulator(SimConfig(seed=5, motion="wave", mounted=mounted))
    rows = []
    for k in range(150):
        if k == 60:
            s.set_targets({"head_y": 0.5, "torso_y": -0.2})
        if k == 100:
            s.hold(["r_arm_el_y"])
        x = s.step()
        rows.append(np.concatenate([x.q, x.qd, x.tau, x.q_des, s.data.qpos]))
    return np.array(rows)


@pytest.mark.parametrize("mounted", [True, False])
def test_simulator_same_bits_either_kernel(monkeypatch: pytest.MonkeyPatch, mounted: bool) -> None:
    pytest.importorskip("numba")
    ref = _readings(monkeypatch, "numpy", mounted)
    assert np.array_equal(ref, _readings(monkeypatch, "numba", mounted))


def test_kernel_choice_is_checked() -> None:
    with pytest.raises(ValueError, match="JOINTGUARD_KERNEL"):
        _kernel.load("fortran")
    assert _kernel.load("numpy") is None
