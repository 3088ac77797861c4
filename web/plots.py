"""Live uPlot charts of one joint: each condition's value beside its threshold, the
momentum residual beside its limit, in units chosen for the signal's size, against
session time, over ≥ 30 s of history.

uPlot (viser's `add_uplot`) resends every array on each update, so the history (all
joints, every frame the viewer sees) is decimated to at most `points` per series for
display: each bucket contributes its minimum and maximum, so a one-cycle spike survives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import viser
import viser.uplot as uplot

from .protocol import ViewFrame

N_SIGNALS = 10  # tau, tau_filtered, (value, threshold) for v3, v2, v1, then |r|, its limit


@dataclass(frozen=True)
class Chart:
    """One chart: buffer columns (a, b), their legend labels, the quantity and base unit."""

    title: str
    cols: tuple[int, int]
    labels: tuple[str, str]
    quantity: str  # "angle", "torque", "torque_rate"


CHARTS = (
    Chart("C1 position change", (6, 7), ("v1 position change", "MAM threshold"), "angle"),
    Chart(
        "C2 tracking error |Pc − Pd|", (4, 5), ("v2 tracking error", "dP_max threshold"), "angle"
    ),
    Chart("C3 torque slope", (2, 3), ("v3 torque slope", "S_max threshold"), "torque_rate"),
    Chart("torque", (0, 1), ("measured Tc", "Hampel-filtered T̂"), "torque"),
    Chart(
        "residual |r| (0 in mode conditions)", (8, 9), ("|r| momentum residual", "limit"), "torque"
    ),
)
_STROKES = ("#1f5fbf", "#d62728")

# (unit label, factor from SI, smallest magnitude it is used for), largest first.
UNITS: dict[str, tuple[tuple[str, float, float], ...]] = {
    "angle": (("rad", 1.0, 0.5), ("mrad", 1e3, 5e-4), ("µrad", 1e6, 0.0)),
    "torque": (("N·m", 1.0, 0.5), ("mN·m", 1e3, 0.0)),
    "torque_rate": (("N·m/s", 1.0, 0.5), ("mN·m/s", 1e3, 0.0)),
}


#: A chart keeps its unit while the signal reads between these numbers in it: a unit change
#: re-creates the chart in the browser (which then drew nothing, now and then, on a
#: residual crossing 0.5 N·m), so a spike entering or leaving the window must not flip it.
KEEP_UNIT = (0.05, 5000.0)


def pick_unit(quantity: str, magnitude: float) -> tuple[str, float]:
    """(label, factor) so that `magnitude` (SI) reads as a number of order 1-1000."""
    for label, factor, least in UNITS[quantity]:
        if magnitude >= least:
            return label, factor
    label, factor, _ = UNITS[quantity][-1]
    return label, factor


class SignalBuffer:
    """The last `size` frames of the signals for all n joints: t (size,),
    x (size, n, N_SIGNALS)."""

    def __init__(self, size: int, n_joints: int) -> None:
        self._t = np.full(size, np.nan)
        self._x = np.full((size, n_joints, N_SIGNALS), np.nan, dtype=np.float32)
        self._i = 0
        self._count = 0
        self._last_cycle = -1

    def push(self, f: ViewFrame) -> None:
        """Append one frame (ignored if its cycle was already stored)."""
        if f.cycle == self._last_cycle:
            return
        self._last_cycle = f.cycle
        i = self._i
        self._t[i] = f.t
        row = self._x[i]
        row[:, 0], row[:, 1] = f.tau, f.tau_filtered
        row[:, 2], row[:, 3] = f.values[:, 2], f.thresholds[:, 2]
        row[:, 4], row[:, 5] = f.values[:, 1], f.thresholds[:, 1]
        row[:, 6], row[:, 7] = f.values[:, 0], f.thresholds[:, 0]
        if f.residual is not None and f.residual_limit is not None:
            row[:, 8], row[:, 9] = np.abs(f.residual), f.residual_limit
        else:
            row[:, 8:] = np.nan
        self._i = (i + 1) % len(self._t)
        self._count = min(self._count + 1, len(self._t))

    @property
    def t_last(self) -> float | None:
        return None if self._count == 0 else float(self._t[(self._i - 1) % len(self._t)])

    def series(self, joint: int) -> tuple[np.ndarray, np.ndarray]:
        """Time (k,) and signals (k, N_SIGNALS) of one joint, oldest first."""
        order = np.roll(np.arange(len(self._t)), -self._i)[-self._count :]
        return self._t[order], self._x[order, joint, :].astype(float)

    def window(
        self, joint: int, t0: float, t1: float, points: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """The frames of `joint` with t0 <= t <= t1, decimated to ≤ `points` rows
        (min and max of each bucket, in time order)."""
        t, x = self.series(joint)
        keep = (t >= t0) & (t <= t1)
        return decimate(t[keep], x[keep], points)

    def clear(self) -> None:
        self._t[:] = np.nan
        self._x[:] = np.nan
        self._i = self._count = 0


def decimate(t: np.ndarray, x: np.ndarray, points: int) -> tuple[np.ndarray, np.ndarray]:
    """(k,) times and (k, c) signals to at most `points` rows: per bucket of
    consecutive rows its first time twice, with the column-wise min then max."""
    k = len(t)
    if k <= points:
        return t, x
    buckets = max(points // 2, 1)
    size = math.ceil(k / buckets)
    pad = buckets * size - k
    # Repeat the last row to fill the final bucket (min/max unchanged by it).
    tt = np.concatenate([t, np.repeat(t[-1:], pad)]).reshape(buckets, size)
    xx = np.concatenate([x, np.repeat(x[-1:], pad, axis=0)]).reshape(buckets, size, -1)
    lo, hi = np.nanmin(xx, axis=1), np.nanmax(xx, axis=1)
    t_out = np.repeat(tt[:, 0], 2)
    x_out = np.empty((2 * buckets, x.shape[1]))
    x_out[0::2], x_out[1::2] = lo, hi
    return t_out, x_out


def _pinned(t, a, b, t0: float, t1: float):
    """The series extended to exactly [t0, t1] by repeating the edge samples, so the x
    range is always the window asked for (viser keeps the x scale relative to the
    data's span, which would drift while the history fills; uPlot takes no NaN)."""
    if t[0] > t0:
        t, a, b = np.r_[t0, t], np.r_[a[0], a], np.r_[b[0], b]
    if t[-1] < t1:
        t, a, b = np.r_[t, t1], np.r_[a, a[-1]], np.r_[b, b[-1]]
    return t, a, b


class JointPlots:
    """The charts of the selected joint: value and threshold per condition, the torque,
    the residual and its limit."""

    def __init__(self, gui: viser.GuiApi, points: int = 300) -> None:
        self._points = points
        self._handles = []
        self._units: list[str | None] = []
        empty, span = np.zeros(2), np.array([0.0, 30.0])  # a real span: see _pinned
        for chart in CHARTS:
            h = gui.add_uplot(
                data=(span, empty, empty),
                series=self._series(chart, "—"),
                title=chart.title,
                aspect=2.2,
                scales={"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(auto=True)},
                axes=self._axes("—"),
                legend=uplot.Legend(show=True),
            )
            self._handles.append(h)
            self._units.append(None)

    @staticmethod
    def _series(chart: Chart, unit: str) -> tuple[uplot.Series, ...]:
        a, b = chart.labels
        return (
            uplot.Series(label="t (s)"),
            uplot.Series(label=f"{a} ({unit})", stroke=_STROKES[0], width=1.5),
            uplot.Series(label=f"{b} ({unit})", stroke=_STROKES[1], width=1.5, dash=(6.0, 4.0)),
        )

    @staticmethod
    def _axes(unit: str) -> tuple[uplot.Axis, ...]:
        return (uplot.Axis(label="session time (s)"), uplot.Axis(label=unit, size=60.0))

    def update(self, buf: SignalBuffer, joint: int, t0: float, t1: float, tag: str = "") -> None:
        """Show `joint`'s signals over session time [t0, t1] (s); `tag` goes in the titles."""
        t, x = buf.window(joint, t0, t1, self._points)
        if len(t) < 2:
            return
        for k, (chart, h) in enumerate(zip(CHARTS, self._handles)):
            a, b = x[:, chart.cols[0]], x[:, chart.cols[1]]
            both = np.concatenate([a, b])
            both = both[np.isfinite(both)]
            mag = float(np.max(np.abs(both))) if both.size else 0.0
            unit, factor = self._unit(k, chart.quantity, mag)
            if unit != self._units[k]:  # a new unit: relabel (rare; re-creates the chart)
                self._units[k] = unit
                h.series = self._series(chart, unit)
                h.axes = self._axes(unit)
            title = f"{chart.title} ({unit}){tag}"
            if h.title != title:
                h.title = title
            # uPlot needs finite floats: gaps (warm-up) are drawn at 0.
            av = np.nan_to_num(a * factor, nan=0.0, posinf=0.0, neginf=0.0)
            bv = np.nan_to_num(b * factor, nan=0.0, posinf=0.0, neginf=0.0)
            h.data = _pinned(t, av, bv, t0, t1)

    def _unit(self, k: int, quantity: str, magnitude: float) -> tuple[str, float]:
        """Chart `k`'s unit: the one it shows while `magnitude` reads within `KEEP_UNIT`
        in it (or is 0: nothing to show), else `pick_unit`'s."""
        current = self._units[k]
        factor = {label: f for label, f, _ in UNITS[quantity]}.get(current or "")
        if factor is not None and (
            magnitude == 0 or KEEP_UNIT[0] <= magnitude * factor < KEEP_UNIT[1]
        ):
            return current or "", factor
        return pick_unit(quantity, magnitude)

    @property
    def units(self) -> list[str | None]:
        """The unit each chart shows now (None before the first update)."""
        return list(self._units)
