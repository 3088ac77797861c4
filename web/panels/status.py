"""The states a supervisor must see at a glance: the stop / hold banner across the 3D
view, the colour legend, and loop health against its target rate (pure HTML builders).

The banner and the legend are `position: fixed` HTML placed in the control panel: they
draw over the canvas, whatever the panel is scrolled to.
"""

from __future__ import annotations

import html
from collections.abc import Mapping, Sequence
from typing import Any

from ..colors import MEANING, STATES, hex_of
from ..protocol import JointMeta, ViewFrame

CLEARED_NOTE_S = 15.0  # s of session time the "stop cleared, holding the pose" note stays
OVERRUN_SHARE = 0.01  # of the target rate: more overruns a minute turn the badge amber
# Across the 3D view, left of the (floating, ~385 px "large") control panel it must not hide.
PANEL_GAP_PX = 408
_BANNER = (
    f"position:fixed;top:0;left:0;right:{PANEL_GAP_PX}px;z-index:1;pointer-events:none;"
    "padding:5px 12px;font:600 15px/1.3 system-ui,sans-serif;color:#fff;"
    "box-shadow:0 2px 6px rgba(0,0,0,.35);border-bottom-right-radius:6px"
)
_RED, _AMBER, _BLUE = "#c8102e", "#b35c00", "#2f5f8f"
# viser's toasts stack over the view's top-left corner, above any HTML of the panel (its
# stacking context): while a banner shows they stack up from above the legend instead,
# so that none covers the banner's text (viser's "software WebGL" notice, a refusal).
_TOASTS_CLEAR = (
    "<style>.mantine-Notifications-root{top:auto!important;bottom:14em!important}</style>"
)


def joint_label(name: str, joints: Sequence[JointMeta]) -> str:
    """`r_arm_wr_p (ID 21)` for a joint name (the name alone if unknown)."""
    for j in joints:
        if j.name == name:
            return f"{j.name} (ID {j.id})"
    return name


def _joint_list(names: Sequence[str], joints: Sequence[JointMeta], most: int = 4) -> str:
    shown = [joint_label(n, joints) for n in list(names)[:most]]
    more = len(names) - len(shown)
    return html.escape(", ".join(shown) + (f" and {more} more" if more > 0 else ""))


def stop_event(f: ViewFrame, t_stop: float) -> Mapping[str, Any] | None:
    """The unplanned event open at `t_stop` (the one that latched the stop), if listed."""
    dt = float(f.health.get("control_dt", 0.008) or 0.008)
    for ev in reversed(list(f.events)[-50:]):
        t0, t1 = float(ev.get("t_start", 0.0)), ev.get("t_end")
        if ev.get("planned"):
            continue
        if t0 <= t_stop + dt and (t1 is None or float(t1) >= t_stop - dt):
            return ev
    return None


def banner_html(f: ViewFrame | None, joints: Sequence[JointMeta]) -> str:
    """The banner across the view: red while a stop is latched (event, joints, time,
    what is refused), tinted while chains hold, a note after a clear; else empty. While
    it shows, viser's toasts move down to the left of the view (`_TOASTS_CLEAR`)."""
    if f is None:
        return ""
    r = f.reaction or {}
    stop = r.get("stop")
    if f.stop_latched or r.get("latched"):
        t = float(stop["t"]) if stop else None
        ev = stop_event(f, t) if t is not None else None
        when = f"at t = {t:.2f} s ({max(f.t - t, 0):.1f} s ago)" if t is not None else ""
        what = f" · event #{ev.get('event_id')}" if ev else ""
        who = f" · joints: {_joint_list(stop['joints'], joints)}" if stop else ""
        return (
            f"<div id='jg-banner' data-state='stop' style='{_BANNER};background:{_RED}'>"
            f"PROTECTIVE STOP latched {when}{what}{who}<br>"
            "<span style='font-weight:400;font-size:13px'>All joints hold. Motions and "
            "targets are refused until <b>Clear protective stop</b>; the robot then keeps "
            f"this pose until a motion is started.</span></div>{_TOASTS_CLEAR}"
        )
    chains = r.get("chains") or {}
    if chains:
        names = ", ".join(html.escape(c.replace("_", " ")) for c in chains)
        since = min(float(info.get("since", f.t)) for info in chains.values())
        flagged = [n for info in chains.values() for n in info.get("flagged") or []]
        by = f" · flagged: {_joint_list(flagged, joints)}" if flagged else ""
        return (
            f"<div id='jg-banner' data-state='hold' style='{_BANNER};background:{_AMBER}'>"
            f"HOLDING {names} since t = {since:.2f} s{by}<br>"
            "<span style='font-weight:400;font-size:13px'>After an unplanned collision; "
            f"released {html.escape(str(f.config.get('hold_time', '?')))} s after the "
            f"chain's last flag (policy hold).</span></div>{_TOASTS_CLEAR}"
        )
    cleared = r.get("last_cleared")
    # Until a motion starts: the clear makes the held pose the goal ("teleop").
    still = f.motion in (None, "teleop", "idle")
    if cleared is not None and 0 <= f.t - float(cleared) < CLEARED_NOTE_S and still:
        return (
            f"<div id='jg-banner' data-state='cleared' style='{_BANNER};background:{_BLUE}'>"
            f"Stop cleared at t = {float(cleared):.2f} s: the robot holds its pose until a "
            f"motion is started.</div>{_TOASTS_CLEAR}"
        )
    return ""


def legend_html() -> str:
    """The colour legend, fixed to the bottom-left of the view."""
    items = "".join(
        f"<div><span style='display:inline-block;width:12px;height:12px;margin-right:5px;"
        f"vertical-align:-2px;border:1px solid #555;background:{hex_of(s)}'></span>"
        f"{html.escape(MEANING[s])}</div>"
        for s in STATES
    )
    return (
        "<div id='jg-legend' style='position:fixed;left:8px;bottom:8px;z-index:4;"
        "pointer-events:none;background:rgba(255,255,255,.88);border:1px solid #bbb;"
        "border-radius:4px;padding:4px 8px;font:12px/1.45 system-ui,sans-serif;color:#222'>"
        f"<b>Link colours</b>{items}"
        "<div style='color:#b34700'>● orange: impact point (size ∝ peak force)</div></div>"
    )


def _overrunning(health: Mapping[str, Any], target: float | None) -> bool:
    """More than `OVERRUN_SHARE` of the last minute's cycles missed their deadline."""
    over = health.get("overruns_per_min")
    if over is None or not target:
        return False
    return float(over) > OVERRUN_SHARE * target * 60.0


def health_html(health: Mapping[str, Any]) -> str:
    """Loop rate against the target (1/control_dt; × a replay's speed), compute time,
    overruns, a garbage-collector pause of half a cycle or more in the last minute, errors;
    green when on rate, amber/red when behind (amber too while more than `OVERRUN_SHARE`
    of the last minute's cycles overran), grey while a replay is paused or ended."""
    if not health:
        return "<div>loop health: no data yet</div>"
    dt = health.get("control_dt")
    target = 1.0 / float(dt) if dt else None
    hz = health.get("cycle_hz")
    fast = bool(health.get("fast"))
    replay = health.get("replay")
    idle = None  # a replay that is not playing: the loop waits, by design
    if isinstance(replay, Mapping):
        if not replay.get("playing"):
            idle = "replay ended" if replay.get("ended") else "replay paused"
        elif replay.get("speed") == "max":
            fast = True
        elif target and isinstance(replay.get("speed"), int | float):
            target *= float(replay["speed"])  # the recording's rate × the replay's speed
    ratio = (float(hz) / target) if (hz and target) else None
    if idle is not None:
        colour, word = "#5f6b7a", idle
    elif fast or ratio is None:
        colour, word = "#2f5f8f", "as fast as possible" if fast else "starting"
    elif ratio >= 0.97 and not _overrunning(health, target):
        colour, word = "#1b7f3b", "on rate"
    elif ratio >= 0.97:  # the mean rate holds, but cycles keep missing their deadline
        colour, word = "#b35c00", "overrunning"
    elif ratio >= 0.8:
        colour, word = "#b35c00", "behind"
    else:
        colour, word = "#c8102e", "far behind"
    rate = f"{float(hz):.1f} Hz" if hz else "—"
    goal = f" / target {target:.0f} Hz" if target else ""
    cm = health.get("compute_ms")
    comp = ""
    if isinstance(cm, Mapping) and cm.get("median") is not None:
        budget = f" of {1000 * float(dt):.0f} ms" if dt else ""
        comp = (
            f" · compute median {float(cm['median']):.2f} ms, "
            f"p99 {float(cm.get('p99') or 0):.2f} ms{budget}"
        )
    over = health.get("overruns_per_min")
    over_s = f" · overruns {float(over):.1f}/min" if over is not None else ""
    err = health.get("errors") or 0
    err_s = f" · <b style='color:#c8102e'>{int(err)} errors</b>" if err else ""
    gc_s = ""
    gc_h = health.get("gc")
    pause = gc_h.get("pause_ms_max") if isinstance(gc_h, Mapping) else None
    if pause is not None and dt and float(pause) >= 500 * float(dt):  # half a cycle or more
        gc_s = f" · <b style='color:#b35c00'>GC pause {float(pause):.1f} ms</b>"
    return (
        f"<div id='jg-health' data-state='{word}' "
        "style='font:12px system-ui,sans-serif;padding:0 0.75em;height:2.8em;"
        "line-height:1.4em;overflow-y:auto'>"  # two lines, fixed: nothing below moves
        f"<span style='background:{colour};color:#fff;border-radius:3px;padding:1px 6px'>"
        f"loop {rate}{goal} · {word}</span>{comp}{over_s}{gc_s}{err_s}</div>"
    )
