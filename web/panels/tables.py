"""HTML for the per-joint table, the marked links and the status line (pure functions)."""

from __future__ import annotations

import html
from collections.abc import Sequence

import numpy as np

from ..colors import STATES
from ..protocol import JointMeta, ViewFrame

_CSS = (
    "<style>.jg{border-collapse:collapse}"
    ".jg td,.jg th{padding:0 3px;font-size:10px;white-space:nowrap;text-align:right}"
    ".jg th{text-align:center}.jg .l{text-align:left}.jg .on{background:#f6b73c}"
    ".jg .hit{background:#e63b3b;color:#fff}.jg .pl{background:#009aaa;color:#fff}"
    ".jg .ft{background:#c850dc;color:#fff}</style>"
)


_UNIT = (1e3, 1e3, 1.0)  # rad → mrad for the two position conditions


def _fmt(x: float) -> str:
    """Two significant digits, never an exponent (the table is narrow)."""
    if not np.isfinite(x):
        return "—"
    ax = abs(x)
    if ax < 5e-4:
        return "0"
    if ax >= 10:
        return f"{x:.0f}"
    digits = max(0, 1 - int(np.floor(np.log10(ax))))
    return f"{x:.{digits}f}"


def joint_table(joints: Sequence[JointMeta], f: ViewFrame) -> str:
    """One row per joint: ID, name, servo, C1-C3, collision, value / threshold."""
    rows = []
    for i, j in enumerate(joints):
        c = f.conditions[i]
        cls = "ft" if f.fault[i] else "pl" if f.planned[i] else ""
        cls = cls or ("hit" if f.collision[i] else "")
        name, servo = html.escape(j.name), html.escape(j.servo)
        cells = [f"<td>{j.id}</td><td class='l'>{name}</td><td>{servo}</td>"]
        bits = " ".join(
            f"<span class='{'on' if c[k] else ''}'>{int(c[k])}</span>" for k in range(3)
        )
        cells.append(f"<td style='text-align:center'>{bits}</td>")
        cells.append(f"<td class='{cls}'>{'X' if f.collision[i] else ''}</td>")
        cells += [
            f"<td class='{'on' if c[k] else ''}'>{_fmt(f.values[i, k] * _UNIT[k])} / "
            f"{_fmt(f.thresholds[i, k] * _UNIT[k])}</td>"
            for k in range(3)
        ]
        rows.append(f"<tr>{''.join(cells)}</tr>")
    head = (
        "<tr><th>ID</th><th>joint</th><th>servo</th><th>C1 C2 C3</th><th>coll</th>"
        "<th>v1/MAM<br>mrad</th><th>v2/dP<br>mrad</th><th>v3/S<br>N·m/s</th></tr>"
    )
    state = "" if f.ready else "<p>detector warming up (window not full)</p>"
    return (
        f"{_CSS}{state}<div style='overflow-x:auto'><table class='jg'>{head}{''.join(rows)}"
        "</table></div>"
    )


_MARK_ORDER = (
    ("collision", "collision (red)"),
    ("fault", "sensor fault (purple)"),
    ("planned_hit", "planned contact felt (deep teal)"),
    ("planned", "planned contact declared (teal)"),
    ("held", "held (pink)"),
)


def _links(names: Sequence[str], most: int = 6) -> str:
    if len(names) <= most:
        return ", ".join(names)
    return f"{len(names)} links"


def fixed_lines(text: str, lines: int) -> str:
    """`text` (plain; **bold** spans) as HTML in a box exactly `lines` lines high, scrolled
    when longer: the panels below stay where they are however the text changes (with
    many flags, the controls under a growing list moved under the mouse)."""
    parts = html.escape(text).split("**")
    body = "".join(f"<b>{p}</b>" if i % 2 else p for i, p in enumerate(parts))
    return (
        f"<div style='height:{1.4 * lines:.2f}em;line-height:1.4em;overflow-y:auto;"
        f"font:13px system-ui,sans-serif;padding:0 0.75em'>{body}</div>"
    )


def marks_text(links: Sequence[str], codes: Sequence[int]) -> str:
    """Which links the 3D view marks now, by state (the same codes that colour them)."""
    by_state: dict[str, list[str]] = {}
    for link, code in zip(links, codes):
        by_state.setdefault(STATES[int(code)], []).append(link)
    # Names for what happened (collision, fault, planned); a count for the held chains.
    parts = [
        f"{label}: {_links(by_state[s]) if s == 'held' else ', '.join(by_state[s])}"
        for s, label in _MARK_ORDER
        if s in by_state
    ]
    n_cond = len(by_state.get("condition", ()))
    if n_cond:
        parts.append(f"condition violated (orange): {n_cond} link{'' if n_cond == 1 else 's'}")
    return "marked links · " + (" · ".join(parts) if parts else "none")


def banner(f: ViewFrame | None) -> str:
    if f is None:
        return "**Waiting for the first cycle…**"
    if f.stop_latched:
        return "**PROTECTIVE STOP LATCHED** (details in the red banner) · clear it below."
    if not f.held:
        held = "none"
    elif len(f.held) > 4:
        held = f"{len(f.held)} joints"
    else:
        held = ", ".join(sorted(f.held))
    warm = "" if f.ready else " · warming up"
    return (
        f"t = {f.t:.2f} s · source **{f.source}** · policy **{f.policy}** · holding: {held}{warm}"
    )
