"""Live uPlot charts of one selected joint, fed from a ring buffer."""

from __future__ import annotations

import numpy as np
import viser
import viser.uplot as uplot

from .protocol import ViewFrame

# (title, series labels, colours); each row of the buffer stores 8 signals.
CHARTS = (
    ("torque (N·m)", ("raw Tc", "filtered T̂"), ("#1f77b4", "#ff7f0e")),
    ("torque slope (N·m/s)", ("v3", "S_max"), ("#2ca02c", "#d62728")),
    ("|Pc − Pd| (rad)", ("v2", "dP_max"), ("#9467bd", "#d62728")),
    ("position change (rad)", ("v1", "MAM"), ("#8c564b", "#d62728")),
)


class SignalBuffer:
    """Last `size` cycles of 8 signals for all n joints: (size, n, 8) and t (size,)."""

    def __init__(self, size: int, n_joints: int) -> None:
        self._t = np.full(size, np.nan)
        self._x = np.full((size, n_joints, 8), np.nan)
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
        self._i = (i + 1) % len(self._t)
        self._count = min(self._count + 1, len(self._t))

    def series(self, joint: int) -> tuple[np.ndarray, np.ndarray]:
        """Time (k,) and signals (k, 8) of one joint, oldest first."""
        order = np.roll(np.arange(len(self._t)), -self._i)[-self._count :]
        return self._t[order], self._x[order, joint, :]

    def clear(self) -> None:
        self._t[:] = np.nan
        self._x[:] = np.nan
        self._i = self._count = 0


class JointPlots:
    """Four uPlot charts of the joint selected in the panel."""

    def __init__(self, gui: viser.GuiApi) -> None:
        empty = np.zeros(2)
        self._handles = []
        for title, labels, colours in CHARTS:
            series = (
                uplot.Series(label="t (s)"),
                *(uplot.Series(label=lb, stroke=c, width=1.5) for lb, c in zip(labels, colours)),
            )
            h = gui.add_uplot(
                data=(empty, empty, empty),
                series=series,
                title=title,
                aspect=2.0,
                scales={"x": uplot.Scale(time=False, auto=True)},
                legend=uplot.Legend(show=True),
            )
            self._handles.append(h)

    def update(self, buf: SignalBuffer, joint: int) -> None:
        t, x = buf.series(joint)
        if len(t) < 2:
            return
        # uPlot needs finite floats; NaN gaps become None-like breaks, but
        # keep it simple and replace them with 0.
        x = np.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0)
        for k, h in enumerate(self._handles):
            h.data = (t, x[:, 2 * k], x[:, 2 * k + 1])
