"""The event log: one row per collision event, filterable, in a scrollable table.

Rows say what a supervisor asks of an event, as the paper's tables do: which joints
(names and IDs) and how long after the hit's first contact each was flagged, how long
the event lasted, which conditions were violated, whether it was planned, and the hit it
was matched to with that hit's peak force.
"""

from __future__ import annotations

import html
from collections.abc import Mapping, Sequence
from typing import Any, Literal, get_args

import viser

from ..colors import hex_of
from ..protocol import JointMeta

EventFilter = Literal["all", "unplanned", "planned", "false alarm", "matched hit", "unflagged hit"]
FILTERS: tuple[str, ...] = get_args(EventFilter)
MAX_ROWS = 100  # newest rows sent to the browser (the whole log is in GET /api/events)

_CSS = (
    "<style>.jgev{border-collapse:collapse;font:12px system-ui,sans-serif;width:100%}"
    ".jgev td,.jgev th{padding:2px 5px;text-align:left;vertical-align:top}"
    ".jgev tbody{border-bottom:1px solid #ddd}.jgev thead{position:sticky;top:0;"
    "background:#f2f2f2}.jgev tr.top td{padding-top:4px}"
    ".jgev .n{text-align:right;white-space:nowrap}"
    ".jgev .unpl{color:#fff;background:#c8102e;border-radius:3px;padding:0 4px}"
    f".jgev .pl{{background:{hex_of('planned_hit')};color:#fff;border-radius:3px;padding:0 4px}}"
    ".jgev .fa{background:#888;color:#fff;border-radius:3px;padding:0 4px}"
    ".jgev .miss{background:#d97706;color:#fff;border-radius:3px;padding:0 4px}"
    ".jgev .bits b{color:#c8102e}</style>"
)


def kind_of(ev: Mapping[str, Any]) -> str:
    """ "planned", "unplanned" (matched to a hit, or to a contact with an obstacle) or
    "false alarm" (neither)."""
    if ev.get("planned"):
        return "planned"
    real = ev.get("hit_id") is not None or ev.get("contact_id") is not None
    return "unplanned" if real else "false alarm"


def keep(ev: Mapping[str, Any], which: str) -> bool:
    if which == "all":
        return True
    if which == "unflagged hit":  # rows of hits, not of events
        return False
    if which == "matched hit":
        return ev.get("hit_id") is not None
    if which == "unplanned":
        return not ev.get("planned")
    return kind_of(ev) == which


#: What the condition letters of the rows mean, under the table.
KEY = (
    "<div id='jg-events-key' style='font:11px sans-serif;color:#666'>C1 position change · "
    "C2 tracking error · C3 torque slope (bold: over its threshold) · R momentum residual "
    "(the model-based detector)</div>"
)


def _bits(conditions: Sequence[Any], residual: bool = False) -> str:
    """C1-C3 at the joint's first flag, bold where violated, then R where the momentum
    residual flagged it (a joint the residual alone flagged has C1-C3 all grey)."""
    out = "".join(
        f"<b>C{k + 1}</b> " if bool(c) else f"<span style='color:#aaa'>C{k + 1}</span> "
        for k, c in enumerate(list(conditions)[:3])
    )
    return out + ("<b title='momentum residual'>R</b> " if residual else "")


def _contact_cause(contact_id: Any, contacts: Sequence[Mapping[str, Any]]) -> str:
    """ "contact #3: r_arm_wr_p_link → obstacle #1 (hand), peak 190 N > limit 140 N"."""
    c = next((c for c in contacts if c.get("contact_id") == contact_id), None)
    if c is None:
        return f"contact #{html.escape(str(contact_id))} with an obstacle (Obstacles tab)"
    force, limit = float(c.get("peak_force") or 0.0), float(c.get("limit") or 0.0)
    over = c.get("verdict") == "exceeded"
    verdict = "<b style='color:#c8102e'>OVER LIMIT</b>" if over else "within the limit"
    return (
        f"contact #{html.escape(str(contact_id))}: {html.escape(str(c.get('link')))} → "
        f"obstacle #{html.escape(str(c.get('obstacle_id')))} "
        f"({html.escape(str(c.get('region')))}), peak {force:.0f} N "
        f"{'>' if over else '≤'} limit {limit:.0f} N, {verdict}"
    )


def event_rows(
    events: Sequence[Mapping[str, Any]],
    hits: Sequence[Mapping[str, Any]],
    joints: Sequence[JointMeta],
    which: str = "all",
    limit: int = MAX_ROWS,
    contacts: Sequence[Mapping[str, Any]] = (),
) -> list[str]:
    """`<tbody>` strings, newest first, of the events passing filter `which` (an event
    matched to a contact with an obstacle names it, with `contacts`' peak and limit) and,
    for "all" and "unflagged hit", of the hits no joint flagged (`flagged` false: the
    session's verdict once the hit's matching window has passed)."""
    # Newest first across both: an event row's time is its start, a hit row's its contact.
    timed = [
        *_event_rows(events, hits, joints, which, limit, contacts),
        *_unflagged_rows(hits, which),
    ]
    timed.sort(key=lambda tr: -tr[0])  # stable: events of one start keep their order
    return [r for _, r in timed[:limit]]


def _why_unflagged(link: str) -> str:
    """The likely reason a hit on `link` went unflagged, for the links where one is known."""
    if "chest" in link or "torso" in link or "body" in link:
        return (
            " <span style='color:#777'>A force with no moment about any joint (a frontal "
            "chest hit on the mounted robot) loads none of them.</span>"
        )
    return ""


def _unflagged(hits: Sequence[Mapping[str, Any]], which: str) -> list[Mapping[str, Any]]:
    """The hits no joint flagged, where filter `which` shows them."""
    if which not in ("all", "unflagged hit"):
        return []
    return [h for h in hits if h.get("flagged") is False]


def _unflagged_rows(hits: Sequence[Mapping[str, Any]], which: str) -> list[tuple[float, str]]:
    out = []
    for h in _unflagged(hits, which):
        t = float(h.get("t_contact") or 0.0)
        force = float(h.get("peak_force") or 0.0)
        out.append(
            (
                t,
                f"<tbody data-hit='{h.get('hit_id')}' data-kind='unflagged hit'>"
                f"<tr class='top'><td class='n'>hit</td><td class='n'>{t:.2f} s</td>"
                "<td><span class='miss'>not flagged</span></td><td class='n'></td></tr>"
                f"<tr><td></td><td colspan='3'>hit #{h.get('hit_id')} on "
                f"{html.escape(str(h.get('link')))}, peak force {force:.0f} N: no joint "
                f"flagged it.{_why_unflagged(str(h.get('link')))}</td></tr></tbody>",
            )
        )
    return out


def _event_rows(
    events: Sequence[Mapping[str, Any]],
    hits: Sequence[Mapping[str, Any]],
    joints: Sequence[JointMeta],
    which: str,
    limit: int,
    contacts: Sequence[Mapping[str, Any]],
) -> list[tuple[float, str]]:
    """`event_rows` of the events only, as (t_start, row) pairs."""
    by_hit = {h.get("hit_id"): h for h in hits}
    by_contact = {c.get("contact_id"): c for c in contacts}
    name_of = {j.id: j.name for j in joints}
    rows: list[tuple[float, str]] = []
    for ev in reversed(list(events)):
        if not keep(ev, which):
            continue
        hit = by_hit.get(ev.get("hit_id"))
        t_start = float(ev.get("t_start") or 0.0)
        touch = by_contact.get(ev.get("contact_id")) if ev.get("contact_id") is not None else None
        t_contact = (hit or touch or {}).get("t_contact")
        t0 = float(t_contact) if t_contact is not None else t_start
        after = "after contact" if t_contact is not None else "after start"
        t_end = ev.get("t_end")
        dur = f"{1000 * (float(t_end) - t_start):.0f} ms" if t_end is not None else "open"
        kind = kind_of(ev)
        cls = {"planned": "pl", "unplanned": "unpl", "false alarm": "fa"}[kind]
        lines = []
        for jj in sorted(ev.get("joints", ()), key=lambda j: j.get("t_first", 0.0)):
            jid = jj.get("id")
            name = html.escape(str(name_of.get(jid, "?")))
            ms = 1000 * (float(jj.get("t_first", t0)) - t0)
            mark = " <i>(planned)</i>" if jj.get("planned") else ""
            lines.append(
                f"{name} (ID {jid}) +{ms:.0f} ms <span class='bits'>"
                f"{_bits(jj.get('conditions', ()), bool(jj.get('residual')))}</span>{mark}"
            )
        if hit:
            force = float(hit.get("peak_force") or 0.0)
            cause = (
                f"hit #{hit.get('hit_id')} on {html.escape(str(hit.get('link')))}, "
                f"peak force {force:.0f} N"
            )
        elif ev.get("contact_id") is not None:
            cause = _contact_cause(ev["contact_id"], contacts)
        else:
            cause = "no hit matched"
        # Two lines per event, so that the narrow panel shows it whole: the summary, then
        # the cause and the joints across the table's width.
        row = (
            f"<tbody data-event='{ev.get('event_id')}' data-kind='{kind}'>"
            f"<tr class='top'><td class='n'>#{ev.get('event_id')}</td>"
            f"<td class='n'>{t_start:.2f} s</td>"
            f"<td><span class='{cls}'>{kind}</span></td><td class='n'>{dur}</td></tr>"
            f"<tr><td></td><td colspan='3'>{cause}<br>{'<br>'.join(lines)}"
            f"<div style='color:#777'>times {after}</div></td></tr></tbody>"
        )
        rows.append((t_start, row))
        if len(rows) >= limit:
            break
    return rows


def event_table(
    events: Sequence[Mapping[str, Any]],
    hits: Sequence[Mapping[str, Any]],
    joints: Sequence[JointMeta],
    which: str = "all",
    height: str = "55vh",
    contacts: Sequence[Mapping[str, Any]] = (),
) -> str:
    """The log as a scrollable HTML table (`height`: its CSS max-height)."""
    rows = event_rows(events, hits, joints, which, contacts=contacts)
    total = sum(1 for ev in events if keep(ev, which)) + len(_unflagged(hits, which))
    if not rows:
        if which == "unflagged hit":
            return "<p id='jg-events-empty'>No hit has gone unflagged.</p>"
        what = "" if which == "all" else f" ({which})"
        return f"<p id='jg-events-empty'>No collision events{what} yet.</p>"
    head = (
        "<thead><tr><th class='n'>#</th><th class='n'>start</th><th>kind</th>"
        "<th class='n'>duration</th></tr>"
        "<tr><th></th><th colspan='3'>matched hit · joints: first flag after the hit's "
        "contact · conditions at that flag</th></tr></thead>"
    )
    note = (
        f"<div style='font:11px sans-serif;color:#666'>newest {len(rows)} of {total}"
        " (all of them: GET /api/events)</div>"
        if total > len(rows)
        else ""
    ) + KEY
    # The scroller is viser's own element around this HTML (CSS :has), not a div of ours:
    # a new event replaces this HTML, and a div of ours would come back scrolled to the
    # top, losing the reader's place among older entries; viser's element keeps its
    # scroll position across the replacement.
    size = "".join(ch for ch in height if ch.isalnum())
    return (
        f"{_CSS}<style>div:has(> #jg-events.h{size}){{max-height:{height};overflow:auto}}"
        f"</style><div id='jg-events' class='h{size}'>"
        f"<table class='jgev'>{head}{''.join(rows)}</table></div>{note}"
    )


class EventLogWindow:
    """A wide floating window with the whole log, per browser tab (its own filter)."""

    def __init__(self, client: viser.ClientHandle, joints: Sequence[JointMeta], jump) -> None:
        self._client, self._joints, self._jump = client, list(joints), jump
        self._panel: viser.PanelHandle | None = None
        self._html: viser.GuiHtmlHandle | None = None
        self._filter: viser.GuiDropdownHandle[str] | None = None
        self._last = ""
        self._seen: tuple = ()

    @property
    def is_open(self) -> bool:
        return self._panel is not None

    def open(self, events, hits, contacts=()) -> None:
        if self._panel is not None:
            return
        gui = self._client.gui
        panel = gui.add_panel()
        with panel.add_tab("Event log"):
            self._filter = gui.add_dropdown("show", FILTERS, initial_value="all")
            newest = events[-1].get("event_id") if events else None
            self._event = gui.add_number("event # to plot", int(newest or 1), min=1, step=1)
            go = gui.add_button("Plot this event")
            note = gui.add_markdown("")
            close = gui.add_button("Close the event log")
            table = event_table(events, hits, self._joints, "all", "60vh", contacts=contacts)
            self._html = gui.add_html(table)
        self._filter.on_update(lambda _: setattr(self, "_last", ""))  # redrawn next refresh

        def plot(_) -> None:
            missing = self._jump(int(self._event.value))
            note.content = f"*{missing}*" if missing else "Plotted: see the Plots tab."

        go.on_click(plot)
        close.on_click(lambda _: self.close())
        panel.float(x=10, y=60, width=820, height=480)
        self._panel = panel

    def refresh(self, events, hits, contacts=()) -> None:
        """Redraw from the newest events and hits (only if the table changed)."""
        if self._html is None or self._filter is None:
            return
        which = str(self._filter.value)
        seen = self._seen
        same = seen and seen[0] is events and seen[1] is hits and seen[3] is contacts
        if self._last and same and seen[2] == which:
            return  # the same snapshots (replaced, never mutated, by the session)
        self._seen = (events, hits, which, contacts)
        text = event_table(events, hits, self._joints, which, "60vh", contacts=contacts)
        if text != self._last:
            self._last = text
            self._html.content = text

    def close(self) -> None:
        panel, self._panel, self._html = self._panel, None, None
        if panel is not None:
            panel.remove()
