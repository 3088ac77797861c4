"""HTML for the per-joint table, the event log and loop health (pure functions)."""

from __future__ import annotations

import html
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..colors import STATES
from ..protocol import JointMeta, ViewFrame

_CSS = (
    "<style>.jg{border-collapse:collapse}"
    ".jg td,.jg th{padding:0 3px;font-size:10px;white-space:nowrap;text-align:right}"
    ".jg th{text-align:center}.jg .l{text-align:left}.jg .on{background:#f6b73c}"
    ".jg .hit{background:#e63b3b;color:#fff}.jg .pl{background:#6fa0f0}"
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
        cls = "ft" if f.fault[i] else "pl" if f.planned[i] and f.collision[i] else ""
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


def event_log(events: Sequence[Mapping[str, Any]], hits: Sequence[Mapping[str, Any]]) -> str:
    """Newest events first, like the paper's tables: joint ID and the time of its
    first flag after the matched hit's first contact (ms)."""
    if not events:
        return "<p>No collision events yet.</p>"
    by_id = {h.get("hit_id"): h for h in hits}
    rows = []
    for ev in list(events)[::-1][:12]:
        hit = by_id.get(ev.get("hit_id"))
        t0 = hit.get("t_contact") if hit else None
        t0 = float(t0) if t0 is not None else float(ev.get("t_start", 0.0))
        ref = f"hit {hit['hit_id']} on {html.escape(str(hit.get('link')))}" if hit else "no hit"
        joints = sorted(ev.get("joints", ()), key=lambda jj: jj.get("t_first", 0.0))
        cells = ", ".join(
            f"{jj.get('id')} (+{1000 * (float(jj.get('t_first', t0)) - t0):.0f} ms)"
            for jj in joints
        )
        kind = "planned" if ev.get("planned") else "collision"
        rows.append(
            f"<tr><td>{ev.get('event_id')}</td><td>{float(ev.get('t_start', 0)):.2f}</td>"
            f"<td class='l'>{kind}</td><td class='l'>{ref}</td>"
            f"<td class='l' style='white-space:normal'>{cells}</td></tr>"
        )
    head = (
        "<tr><th>#</th><th>t (s)</th><th>kind</th><th>cause</th>"
        "<th>joint ID (+ms after the hit's contact, else the event's start)</th></tr>"
    )
    return f"{_CSS}<table class='jg'>{head}{''.join(rows)}</table>"


HEALTH_KEYS = ("cycle_hz", "compute_ms", "overruns", "overruns_per_min", "errors", "last_error")


def health_text(health: Mapping[str, Any]) -> str:
    """Loop health as one markdown line: rate, compute time, overruns, errors
    (falls back to every key the session reports)."""
    if not health:
        return "*loop health: no data yet*"
    keys = [k for k in HEALTH_KEYS if k in health] or list(health)
    parts = []
    for k in keys:
        v = health[k]
        if v is None:
            continue
        if isinstance(v, Mapping):
            v = " / ".join(f"{kk} {_num(vv)}" for kk, vv in v.items())
        else:
            v = _num(v)
        parts.append(f"{k}: **{v}**")
    return "loop · " + " · ".join(parts)


def _num(v: Any) -> str:
    return f"{v:.3g}" if isinstance(v, float) else html.escape(str(v))


_MARK_ORDER = (
    ("collision", "collision (red)"),
    ("fault", "sensor fault (purple)"),
    ("planned", "planned (blue)"),
)


def marks_text(links: Sequence[str], codes: Sequence[int]) -> str:
    """Which links the 3D view marks now, by state (the same codes that colour them)."""
    by_state: dict[str, list[str]] = {}
    for link, code in zip(links, codes):
        by_state.setdefault(STATES[int(code)], []).append(link)
    parts = [f"{label}: {', '.join(by_state[s])}" for s, label in _MARK_ORDER if s in by_state]
    n_cond = len(by_state.get("condition", ()))
    if n_cond:
        parts.append(f"condition violated (orange): {n_cond} links")
    return "marked links · " + (" · ".join(parts) if parts else "none")


def banner(f: ViewFrame | None) -> str:
    if f is None:
        return "**Waiting for the first cycle…**"
    if f.stop_latched:
        return "## PROTECTIVE STOP LATCHED\nClear it below once the robot is safe."
    if not f.held:
        held = "none"
    elif len(f.held) > 4:
        held = f"{len(f.held)} joints"
    else:
        held = ", ".join(sorted(f.held))
    warm = "" if f.ready else " · *warming up*"
    return (
        f"t = {f.t:.2f} s · source **{f.source}** · policy **{f.policy}** · holding: {held}{warm}"
    )
