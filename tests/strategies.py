"""Hypothesis strategies shared by the detector tests."""

import numpy as np
from hypothesis import strategies as st

from detector import DetectorConfig


@st.composite
def configs(draw, max_window: int = 12) -> DetectorConfig:
    window = draw(st.integers(3, max_window))
    hw = draw(st.sampled_from([w for w in (1, 3, 5, 7, 9) if w <= window]))
    trip = st.tuples(*[st.sampled_from([0.5, 1.0, 1.0, 2.0])] * 3)
    floors = st.tuples(*[st.sampled_from([0.0, 0.0, 1e-4, 0.01, 1.0])] * 3)
    return DetectorConfig(
        window=window,
        hampel_window=hw,
        n_sigmas=draw(st.sampled_from([0.0, 1.0, 2.0, 3.0, 4.5])),
        fill=draw(st.sampled_from(["linear", "clip"])),
        update=draw(st.sampled_from(["block", "sliding"])),
        fusion=draw(st.sampled_from(["all", "any", "majority"])),
        scale=draw(trip),
        floor=draw(floors),
    )


@st.composite
def signals(draw, max_t: int = 60, max_n: int = 4, nonfinite: bool = False):
    """(q, qd, tau, q_des), each (T, n): noise, steps, glitches, quantisation."""
    t = draw(st.integers(1, max_t))
    n = draw(st.integers(1, max_n))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    base = rng.normal(0, 1, (4, t, n)).cumsum(axis=1) * draw(st.sampled_from([1e-3, 0.05, 1.0]))
    base += rng.normal(0, draw(st.sampled_from([0.0, 1e-4, 0.1])), base.shape)
    if draw(st.booleans()):  # coarse quantisation: MADs of 0
        base = np.round(base * 20) / 20
    if draw(st.booleans()):  # single-sample glitches and impacts
        mask = rng.random((t, n)) < 0.05
        base[2][mask] += rng.normal(0, 10, mask.sum())
    if nonfinite and draw(st.booleans()):
        mask = rng.random((4, t, n)) < draw(st.sampled_from([0.02, 0.2, 0.6]))
        base[mask] = rng.choice([np.nan, np.inf, -np.inf], mask.sum())
    return tuple(base)
