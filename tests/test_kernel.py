"""The compiled kernel (detector/_kernel_impl.py) against the numpy path (the reference):
golden cases, random series with every option, chunked runs, and the fallback without
numba (docs/detector.md, "Kernel")."""

import itertools
import json
import os
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from strategies import configs, signals

from detector import Detector, DetectorConfig, Series, _kernel, detect

pytest.importorskip("numba")

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = sorted((Path(__file__).parent / "data" / "golden").glob("*.npz"))
FIELDS = [f.name for f in fields(Series) if f.name != "joint_ids"]
SETTINGS = settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@contextmanager
def kernel(choice: str) -> Iterator[None]:
    """Run the body on the given implementation, then back to the one before."""
    before = _kernel.name()
    _kernel.use(choice)  # type: ignore[arg-type]
    try:
        yield
    finally:
        _kernel.use(before)  # type: ignore[arg-type]


def _same(a: Series, b: Series) -> None:
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def _stream(sig, cfg, momentum=None, beta=None) -> Series:
    q = sig[0]
    det = Detector(cfg, n_joints=q.shape[1])
    outs = [
        det.step(
            *(s[k] for s in sig),
            momentum=None if momentum is None else momentum[k],
            beta=None if beta is None else beta[k],
        )
        for k in range(len(q))
    ]
    kw = {f: np.array([getattr(o, f) for o in outs]) for f in FIELDS}
    return Series(joint_ids=det.joint_ids, **kw)


@st.composite
def every_option(draw, max_window: int = 12) -> DetectorConfig:
    """`configs()` plus the command-aware options (condition 1 tracking, grace)."""
    cfg = draw(configs(max_window))
    g = draw(st.integers(0, 3 * cfg.window))  # a grace may reach past the samples held
    return cfg.replace(
        condition1=draw(st.sampled_from(["position", "tracking"])),
        grace=g * cfg.dt,
        grace_jerk=draw(st.sampled_from([1e-3, 3.0, 1e3])),
        grace_trigger=draw(st.sampled_from(["jerk", "jerk+start"])),
        grace_scale=draw(st.sampled_from([1.0, 1.5, 4.0])),
    )


def test_the_kernel_is_active_by_default():
    assert os.environ.get(_kernel.ENV, "auto") != "auto" or _kernel.name() == "numba"
    assert _kernel.warm() is not None


@pytest.mark.parametrize("path", GOLDEN, ids=[p.stem for p in GOLDEN])
def test_kernel_equals_numpy_on_golden_cases(path):
    d = np.load(path)
    cfg = DetectorConfig.from_dict(json.loads(str(d["config"])))
    sig = tuple(d[k] for k in ("q", "qd", "tau", "q_des"))
    with kernel("numpy"):
        ref, ref_step = detect(*sig, cfg), _stream(sig, cfg)
    with kernel("numba"):
        got, got_step = detect(*sig, cfg), _stream(sig, cfg)
    _same(got, ref)
    _same(got_step, ref_step)
    np.testing.assert_array_equal(got.collision, d["final"])


@SETTINGS
@given(sig=signals(nonfinite=True), cfg=every_option())
def test_kernel_equals_numpy_on_random_series(sig, cfg):
    with kernel("numpy"):
        ref = detect(*sig, cfg)
    with kernel("numba"):
        _same(detect(*sig, cfg), ref)
        _same(_stream(sig, cfg), ref)


def _servo_gate(servo: str | None, n: int) -> dict:
    """The servo gate's settings for `n` joints (law 20 (q_des − q) − 0.3 q̇): None (off),
    "reading", "servo" or "servo-limited" (the law clipped at ±2 N·m)."""
    if servo is None:
        return {}
    return dict(
        residual_gate=(0.5,) * n,
        residual_servo_kp=(20.0,) * n,
        residual_servo_kv=(0.3,) * n,
        residual_servo_limit=(2.0,) * n if servo == "servo-limited" else None,
        residual_torque="reading" if servo == "reading" else "servo",
    )


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    sig=signals(max_t=80, max_n=3, nonfinite=True),
    cfg=every_option(),
    mode=st.sampled_from(["residual", "either", "both"]),
    seed=st.integers(0, 2**16),
    adaptive=st.sampled_from([0.0, 1.0, 3.0]),
    history=st.integers(32, 40),
    guard=st.integers(0, 12),
    median=st.sampled_from([1, 3, 5]),
    servo=st.sampled_from([None, "reading", "servo", "servo-limited"]),
)
def test_kernel_equals_numpy_in_the_residual_modes(
    sig, cfg, mode, seed, adaptive, history, guard, median, servo
):
    """Streaming (`residual._kernel_residual` compiled step) and batch, every residual
    option: the glitch median, the servo gate and its torque, the adaptive limit, grace."""
    t, n = sig[0].shape
    rng = np.random.default_rng(seed)
    momentum = rng.normal(0, 0.05, (t, n)).cumsum(axis=0)
    beta = rng.normal(0, 1.0, (t, n))
    momentum[rng.random((t, n)) < 0.02] = np.nan
    beta[rng.random((t, n)) < 0.02] = np.inf
    gate = _servo_gate(servo, n)
    cfg = cfg.replace(
        mode=mode,
        residual_threshold=(0.5,) * n,
        residual_median=median,
        residual_adaptive=adaptive,
        residual_adaptive_window=history * cfg.dt,
        residual_adaptive_floor=0.05,
        residual_adaptive_guard=guard * cfg.dt,
        **gate,
    )
    with kernel("numpy"):
        ref = detect(*sig, cfg, momentum=momentum, beta=beta)
        _same(_stream(sig, cfg, momentum, beta), ref)
    with kernel("numba"):
        _same(detect(*sig, cfg, momentum=momentum, beta=beta), ref)
        _same(_stream(sig, cfg, momentum, beta), ref)


@SETTINGS
@given(
    sig=signals(max_t=90, nonfinite=True),
    cfg=every_option(),
    cuts=st.lists(st.integers(0, 90), max_size=4),
    impl=st.sampled_from(["numba", "numpy"]),
)
def test_chunked_run_equals_unchunked(sig, cfg, cuts, impl):
    """`Detector.run` over pieces of a recording (any cut points, empty pieces too) gives
    what `detect` gives on the whole of it."""
    t, n = sig[0].shape
    with kernel(impl):
        whole = detect(*sig, cfg)
        det = Detector(cfg, n_joints=n)
        bounds = [0, *sorted(min(c, t) for c in cuts), t]
        parts = [det.run(*(s[a:b] for s in sig)) for a, b in itertools.pairwise(bounds)]
    for name in FIELDS:
        got = np.concatenate([getattr(p, name) for p in parts])
        np.testing.assert_array_equal(got, getattr(whole, name), err_msg=name)


def test_detect_in_chunks_equals_one_chunk(monkeypatch):
    """The batch path stacks its input `CHUNK` rows at a time: any chunk size, same result."""
    from detector import core

    rng = np.random.default_rng(3)
    sig = tuple(rng.normal(0, 1, (4, 700, 5)).cumsum(axis=1))
    sig[2][rng.random((700, 5)) < 0.03] = np.nan
    for update in ("block", "sliding"):
        cfg = DetectorConfig(update=update, grace=0.1, condition1="tracking")
        one = detect(*sig, cfg)
        monkeypatch.setattr(core, "CHUNK", 37)
        _same(detect(*sig, cfg), one)
        monkeypatch.setattr(core, "CHUNK", 4096)


@pytest.mark.parametrize(
    "start, change",
    [
        ("sliding", {"window": 7}),
        ("sliding", {"window": 30}),
        ("sliding", {"hampel_window": 3}),
        ("sliding", {"update": "block"}),
        # A block update keeps the centred statistics of its windows' interiors only.
        ("block", {"update": "sliding"}),
        ("block", {"window": 9}),
    ],
)
def test_kernel_equals_numpy_across_a_reconfigure(start, change):
    rng = np.random.default_rng(5)
    sig = rng.normal(0, 1, (4, 160, 3)).cumsum(axis=1)
    sig[2][rng.random((160, 3)) < 0.05] += 5.0
    sig[0][rng.random((160, 3)) < 0.02] = np.nan  # the kept samples hold some
    cfg = DetectorConfig(update=start, window=12, hampel_window=5)
    runs = []
    for impl in ("numpy", "numba"):
        with kernel(impl):
            det = Detector(cfg, n_joints=3)
            a = det.run(*(s[:70] for s in sig))
            det.reconfigure(cfg.replace(**change))
            runs.append((a, det.run(*(s[70:] for s in sig))))
    for ref, got in zip(runs[0], runs[1]):
        _same(got, ref)


_RESIDUAL = dict(
    mode="either",
    residual_threshold=(0.4,) * 3,
    residual_median=3,
    residual_gate=(0.5,) * 3,
    residual_servo_kp=(20.0,) * 3,
    residual_servo_kv=(0.3,) * 3,
    residual_torque="servo",
    residual_adaptive=3.0,
    residual_adaptive_window=40 * 0.008,
    residual_adaptive_guard=4 * 0.008,
    grace=0.04,
    grace_jerk=50.0,
)


@pytest.mark.parametrize(
    "change",
    [
        {"residual_gain": 30.0, "residual_margin": 0.8},  # observer and peak kept
        {"residual_median": 5},  # a new observer
        {"residual_adaptive_window": 32 * 0.008},  # a new recent peak
        {"residual_gate": None, "residual_torque": "reading"},  # the gate off
        {"residual_torque": "reading", "residual_adaptive": 0.0},
        {"grace": 0.0},
    ],
    ids=lambda c: ",".join(c),
)
def test_the_compiled_residual_step_equals_numpy_across_a_reconfigure(change):
    """The streaming residual's state (observer, gate, recent peak) kept or renewed by a
    live reconfigure exactly as on the numpy path."""
    sig, mom, beta = _quiet_residual(np.random.default_rng(8), 200, 3)
    cfg = DetectorConfig(update="sliding", **_RESIDUAL)
    runs = []
    for impl in ("numpy", "numba"):
        with kernel(impl):
            det = Detector(cfg, n_joints=3)
            a = det.run(*(s[:90] for s in sig), momentum=mom[:90], beta=beta[:90])
            det.reconfigure(cfg.replace(**change))
            b = det.run(*(s[90:] for s in sig), momentum=mom[90:], beta=beta[90:])
            runs.append((a, b))
    assert runs[0][0].residual_flag.any() and (runs[0][0].residual_limit < 0.4).any()
    for ref, got in zip(runs[0], runs[1]):
        _same(got, ref)


def _quiet_residual(rng, t_len: int, n: int, glitches: bool = True):
    """`(sig, momentum, beta)` whose residual stays small (a model that agrees with a servo
    law `20 (q_des − q) − 0.3 q̇`), so that the adaptive limit comes down: sines, a
    commanded step (a grace), torque glitches (for the gate), bumps of β (flags), a NaN."""
    t = np.arange(t_len) * 0.008
    sig = np.empty((4, t_len, n))
    sig[3] = 0.1 * np.sin(np.pi * t)[:, None] * np.linspace(1.0, -0.5, n)
    sig[3][t_len // 2 :, n // 2] += 0.05
    sig[0] = sig[3] + rng.normal(0, 1e-3, (t_len, n))
    sig[1] = np.gradient(sig[0], 0.008, axis=0)
    law = 20.0 * (sig[3] - sig[0]) - 0.3 * sig[1]
    sig[2] = law + rng.normal(0, 0.02, (t_len, n))
    if glitches:
        sig[2][rng.random((t_len, n)) < 0.03] += 5.0
    mom = np.cumsum(law * 0.008, axis=0)
    beta = rng.normal(0, 0.02, (t_len, n))
    for k in rng.integers(50, t_len - 5, 3):
        beta[k : k + 4, rng.integers(n)] += 3.0
    mom[rng.integers(t_len), rng.integers(n)] = np.nan
    return sig, mom, beta


@SETTINGS
@given(
    seed=st.integers(0, 2**16),
    t_len=st.integers(60, 300),
    n=st.integers(1, 4),
    median=st.sampled_from([1, 3, 5]),
    servo=st.sampled_from([None, "reading", "servo"]),
    history=st.integers(32, 60),
    guard=st.integers(0, 12),
    grace=st.integers(0, 5),
    jerk=st.sampled_from([50.0, 1e6]),
)
def test_the_compiled_batch_residual_equals_numpy_where_its_limit_comes_down(
    seed, t_len, n, median, servo, history, guard, grace, jerk
):
    """`detect`'s compiled residual (`residual_run`, `grace_rows`, `limit_run`) against the
    numpy path and the stream, on runs whose adaptive limit is lowered and raised again
    (most of them: `_quiet_residual`; the reconfigure test above checks that it does)."""
    sig, mom, beta = _quiet_residual(np.random.default_rng(seed), t_len, n, servo is not None)
    gate = _servo_gate(servo, n)
    cfg = DetectorConfig(
        update="sliding",
        mode="residual",
        residual_threshold=(0.4,) * n,
        residual_median=median,
        residual_adaptive=3.0,
        residual_adaptive_window=history * 0.008,
        residual_adaptive_guard=guard * 0.008,
        grace=grace * 0.008,
        grace_jerk=jerk,
        **gate,
    )
    with kernel("numpy"):
        ref = detect(*sig, cfg, momentum=mom, beta=beta)
    with kernel("numba"):
        got = detect(*sig, cfg, momentum=mom, beta=beta)
        _same(got, ref)
        if t_len <= 120:
            _same(_stream(sig, cfg, mom, beta), ref)


def test_run_refuses_bad_shapes():
    det = Detector(DetectorConfig(), n_joints=3)
    z = np.zeros((10, 3))
    with pytest.raises(ValueError, match=r"q must have shape \(T, 3\)"):
        det.run(np.zeros(3), z, z, z)
    with pytest.raises(ValueError, match="tau must have shape"):
        det.run(z, z, np.zeros((10, 4)), z)
    assert det.samples_held == 0


def test_the_kernel_refuses_arrays_it_cannot_borrow():
    """`run` reads its arrays through views without a reference count, which are right
    only for C-contiguous memory: any other layout must fail to compile, not read wrong."""
    impl = _kernel.active()
    if impl is None:
        pytest.skip("numba not installed")
    import numba

    @numba.njit
    def borrow(a):
        return impl._borrow(a)[1, 0]

    x = np.arange(12.0).reshape(3, 4)
    assert borrow(x) == 4.0
    with pytest.raises(numba.core.errors.TypingError):
        borrow(x[:, ::2])


_NO_NUMBA = """
import json, sys
sys.modules["numba"] = None  # `import numba` raises ImportError
import numpy as np
from detector import Detector, DetectorConfig, _kernel, detect
assert _kernel.name() == "numpy" and _kernel.warm() is None
ok = 0
for path in sys.argv[1:]:
    d = np.load(path)
    cfg = DetectorConfig.from_dict(json.loads(str(d["config"])))
    sig = [d[k] for k in ("q", "qd", "tau", "q_des")]
    s = detect(*sig, cfg)
    det = Detector(cfg, n_joints=sig[0].shape[1])
    r = det.run(*sig)
    assert (s.collision == d["final"]).all() and (r.collision == d["final"]).all()
    assert (s.conditions == d["flags"]).all() and (s.outliers == d["outliers"]).all()
    np.testing.assert_allclose(s.thresholds, d["thresholds"], rtol=1e-9, atol=1e-12)
    ok += 1
assert "numba" not in sys.modules or sys.modules["numba"] is None
print("golden ok", ok)
"""


def _python(code: str, *args: str, **env: str) -> subprocess.CompletedProcess:
    full = {**os.environ, **env, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-c", code, *args],
        capture_output=True,
        text=True,
        env=full,
        cwd=ROOT,
        timeout=300,
    )


def test_without_numba_the_numpy_path_reproduces_the_golden_vectors():
    proc = _python(_NO_NUMBA, *map(str, GOLDEN), JOINTGUARD_KERNEL="auto")
    assert proc.returncode == 0, proc.stderr
    assert f"golden ok {len(GOLDEN)}" in proc.stdout


def test_forcing_a_missing_kernel_names_the_problem():
    code = "import sys; sys.modules['numba'] = None; import detector"
    proc = _python(code, JOINTGUARD_KERNEL="numba")
    assert proc.returncode != 0
    assert "JOINTGUARD_KERNEL=numba but numba cannot be imported" in proc.stderr


def test_numpy_choice_never_imports_numba():
    code = "import sys, detector; print('numba' in sys.modules, detector._kernel.name())"
    proc = _python(code, JOINTGUARD_KERNEL="numpy")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["False", "numpy"]


def test_unknown_choice_is_refused():
    proc = _python("import detector", JOINTGUARD_KERNEL="fortran")
    assert proc.returncode != 0
    assert "JOINTGUARD_KERNEL must be one of ('auto', 'numba', 'numpy')" in proc.stderr


@SETTINGS
@given(sig=signals(max_t=400, nonfinite=True), cfg=every_option(), workers=st.integers(2, 5))
def test_detect_on_several_threads_equals_one(sig, cfg, workers):
    """`detect` cut into segments, one thread each, each segment's detector started
    `segments.lead(cfg)` cycles early (every option, non-finite samples): what one
    thread gives, which is what the numpy path gives."""
    from detector import segments

    with kernel("numba"), pytest.MonkeyPatch.context() as mp:
        mp.setattr(segments, "MIN_SEGMENT", 1)  # as many segments as the lead-in allows
        one = detect(*sig, cfg, workers=1)
        _same(detect(*sig, cfg, workers=workers), one)
    if len(sig[0]) >= 2 * segments.lead(cfg):  # the case was cut: check it once more
        with kernel("numpy"):
            _same(detect(*sig, cfg), one)


@pytest.mark.parametrize("workers", [0, -1, 1.5, True, "2", 257])
def test_detect_refuses_a_bad_worker_count(workers):
    sig = np.zeros((4, 30, 2))
    with pytest.raises(ValueError, match=r"workers must be an integer 1\.\.256"):
        detect(*sig, workers=workers)


@SETTINGS
@given(
    sig=signals(max_t=120, nonfinite=True),
    median=st.sampled_from([1, 3, 5]),
    seed=st.integers(0, 2**16),
    limit=st.booleans(),
)
def test_compiled_residual_recursions_equal_numpy(sig, median, seed, limit):
    """`residual_series`'s servo gate and observer recursion, compiled, against numpy."""
    from detector.residual import residual_series

    q, qd, tau, q_des = sig
    t, n = tau.shape
    rng = np.random.default_rng(seed)
    p = rng.normal(0, 0.05, (t, n)).cumsum(axis=0)
    beta = rng.normal(0, 1.0, (t, n))
    servo = (np.full(n, 0.5), np.full(n, 20.0), np.full(n, 0.3), np.full(n, 2.0) if limit else None)
    args = (tau, p, beta, 50.0, median, 0.008, *servo, q, qd, q_des)
    with kernel("numpy"):
        ref = residual_series(*args)
    with kernel("numba"):
        got = residual_series(*args)
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_array_equal(a, b)


@settings(max_examples=200, deadline=None)
@given(
    c=st.integers(1, 31),
    seed=st.integers(0, 2**32 - 1),
    step=st.sampled_from([0.0, 0.05, 1.0]),  # 0: ties everywhere
)
def test_the_kernels_median_and_mad_are_the_order_statistics(c, seed, step):
    """`_med_mad` (deviations merged outward from the median) against numpy's medians."""
    from detector import _kernel_impl
    from detector.hampel import MAD_SCALE

    rng = np.random.default_rng(seed)
    x = rng.normal(0, 1, c)
    if step:
        x = np.round(x / step) * step
    else:
        x = np.round(x)
    s = np.sort(x)[None, :]
    med, mad = _kernel_impl._med_mad(s, 0, c)
    ref = np.median(x)
    assert med == ref
    assert mad == MAD_SCALE * np.median(np.abs(x - ref))


@pytest.mark.parametrize("by_rows", [False, True])
@pytest.mark.parametrize("shape", [(0, 29), (1, 3), (15000, 29)])
def test_outputs_are_zeroed_separate_fields_of_one_buffer(by_rows, shape):
    if by_rows:  # as `detect`'s threads do: each its own rows
        arrays = _kernel.outputs(shape, zero=False)
        for arr in arrays:
            arr.view(np.uint8)[...] = 0xA5  # what reused memory may hold
        cut = shape[0] // 3
        _kernel.zero_rows(arrays, cut, shape[0])
        _kernel.zero_rows(arrays, 0, cut)
    else:
        arrays = _kernel.outputs(shape)
    assert len(arrays) == len(_kernel.FIELDS)
    for f, a in zip(_kernel.FIELDS, arrays, strict=True):
        want = (
            (*shape, 3)
            if f in ("values", "thresholds", "ranges", "readings", "conditions")
            else shape
        )
        assert a.shape == want and a.flags.c_contiguous and a.flags.writeable, f
        assert not a.any(), f
    for i, a in enumerate(arrays):  # no two fields share a byte
        a[...] = 1
        assert all(not b.any() for b in arrays[i + 1 :])
    assert {a.dtype for a in arrays} == {np.dtype(bool), np.dtype(np.int64), np.dtype(np.float64)}
