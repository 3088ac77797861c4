"""The view's pure builders: decimation and units of the plots, the event log's rows,
the stop banner, loop health, link colours and the settings panel's field discovery."""

from __future__ import annotations

import dataclasses
import re
from typing import Literal, get_args

import numpy as np
import pytest

from detector import DetectorConfig
from web.colors import PALETTE, STATES, LinkColorer
from web.panels.controls import motion_now
from web.panels.events import event_rows, event_table, kind_of
from web.panels.settings import LABELS, _kind, count_lsb, detector_fields
from web.panels.status import banner_html, health_html
from web.plots import CHARTS, SignalBuffer, decimate, pick_unit
from web.protocol import JointMeta, ViewFrame

JOINTS = [
    JointMeta(5, "r_arm_sh_p2", "r_arm_sh_p2_link", "100W"),
    JointMeta(21, "r_arm_wr_p", "r_arm_wr_p_link", "20W"),
    JointMeta(27, "torso_y", "chest_link", "200W"),
]


def test_decimate_bounds_the_points_and_keeps_a_one_sample_spike():
    t = np.arange(3750) * 0.008  # 30 s at 125 Hz
    x = np.zeros((3750, 2))
    x[1234, 0] = 7.0
    x[2000, 1] = -3.0
    td, xd = decimate(t, x, 300)
    assert len(td) <= 300 and xd.shape == (len(td), 2)
    assert xd[:, 0].max() == 7.0 and xd[:, 1].min() == -3.0
    assert np.all(np.diff(td) >= 0) and td[0] == t[0]
    t2, x2 = decimate(t[:100], x[:100], 300)  # short: unchanged
    assert x2.shape == (100, 2)
    assert len(t2) == 100


@pytest.mark.parametrize(
    ("quantity", "magnitude", "unit"),
    [
        ("angle", 2e-4, "µrad"),
        ("angle", 3e-3, "mrad"),
        ("angle", 0.8, "rad"),
        ("torque", 12.0, "N·m"),
        ("torque_rate", 0.05, "mN·m/s"),
        ("torque_rate", 40.0, "N·m/s"),
    ],
)
def test_units_follow_the_signal_size(quantity, magnitude, unit):
    label, factor = pick_unit(quantity, magnitude)
    assert label == unit
    assert 0.5 <= magnitude * factor < 1000 or label == "rad"


def _frame(**kw) -> ViewFrame:
    n = len(JOINTS)
    z, z3 = np.zeros(n), np.zeros((n, 3))
    base = dict(
        t=10.0, cycle=1, ready=True, qpos=np.zeros(0), q=z, qd=z, tau=z, q_des=z,
        tau_filtered=z, values=z3, thresholds=z3, conditions=z3.astype(bool),
        collision=z.astype(bool), fault=z.astype(bool), planned=z.astype(bool), ranges=z3,
        excess_torque=z,
    )  # fmt: skip
    return ViewFrame(**{**base, **kw})


def test_residual_chart_plots_the_magnitude_beside_the_limit():
    n = len(JOINTS)
    col_r, col_limit = next(c.cols for c in CHARTS if c.title.startswith("residual"))
    buf = SignalBuffer(4, n)
    r, limit = np.linspace(-2.0, 2.0, n), np.full(n, 1.5)
    buf.push(_frame(cycle=1, residual=r, residual_limit=limit))
    buf.push(_frame(cycle=2, t=10.008))  # a backend without the residual: a gap
    _, x = buf.series(n - 1)
    assert x[0, col_r] == pytest.approx(2.0) and x[0, col_limit] == 1.5
    assert np.isnan(x[1, [col_r, col_limit]]).all()
    _, x0 = buf.series(0)
    assert x0[0, col_r] == pytest.approx(2.0)  # |−2|


EVENTS = [
    {
        "event_id": 1, "t_start": 2.0, "t_end": 2.3, "open": False, "planned": False,
        "hit_id": None, "joints": [{"id": 27, "t_first": 2.0, "conditions": [1, 1, 0],
                                    "planned": False}],
    },
    {
        "event_id": 2, "t_start": 5.012, "t_end": 5.11, "open": False, "planned": False,
        "hit_id": 4,
        "joints": [
            {"id": 21, "t_first": 5.012, "conditions": [True, True, True], "planned": False},
            {"id": 5, "t_first": 5.05, "conditions": [False, False, False], "residual": True,
             "planned": False},
        ],
    },
    {
        "event_id": 3, "t_start": 8.0, "t_end": None, "open": True, "planned": True,
        "hit_id": None, "joints": [{"id": 5, "t_first": 8.0, "conditions": [1, 1, 1],
                                    "planned": True}],
    },
]  # fmt: skip
HITS = [{"hit_id": 4, "link": "r_arm_wr_p_link", "t_contact": 5.004, "peak_force": 812.4}]


def test_event_rows_name_joints_times_conditions_and_the_hit():
    rows = event_rows(EVENTS, HITS, JOINTS)
    assert [r.split("data-event='")[1][0] for r in rows] == ["3", "2", "1"]  # newest first
    hit_row = rows[1]
    assert "r_arm_wr_p (ID 21) +8 ms" in hit_row and "r_arm_sh_p2 (ID 5) +46 ms" in hit_row
    assert "peak force 812 N" in hit_row and "hit #4 on r_arm_wr_p_link" in hit_row
    assert "98 ms" in hit_row and "<b>C3</b>" in hit_row  # duration, condition bits
    # The shoulder was flagged by the residual alone: R beside its grey conditions.
    shoulder = hit_row.split("r_arm_sh_p2 (ID 5)")[1].split("</span>")[:4]
    assert "R</b>" in "".join(shoulder) and "R</b>" not in rows[2]
    assert "unplanned" in hit_row
    assert "false alarm" in rows[2] and "no hit matched" in rows[2]
    assert "planned" in rows[0] and "open" in rows[0] and "<i>(planned)</i>" in rows[0]
    assert [kind_of(e) for e in EVENTS] == ["false alarm", "unplanned", "planned"]


@pytest.mark.parametrize(
    ("which", "ids"),
    [("all", ["3", "2", "1"]), ("unplanned", ["2", "1"]), ("planned", ["3"]),
     ("false alarm", ["1"]), ("matched hit", ["2"])],
)  # fmt: skip
def test_event_filter(which, ids):
    rows = event_rows(EVENTS, HITS, JOINTS, which)
    assert [r.split("data-event='")[1][0] for r in rows] == ids
    assert "overflow:auto" in event_table(EVENTS, HITS, JOINTS, which)


def test_a_hit_no_joint_flagged_has_its_own_row_in_time_order():
    unfelt = {"hit_id": 5, "link": "chest_link", "t_contact": 6.0, "peak_force": 744.2,
              "flagged": False, "event_id": None}  # fmt: skip
    pending = {"hit_id": 6, "link": "chest_link", "t_contact": 8.5, "flagged": None}
    hits = [*HITS, unfelt, pending]
    rows = event_rows(EVENTS, hits, JOINTS)
    kinds = [r.split("data-kind='")[1].split("'")[0] for r in rows]
    assert kinds == ["planned", "unflagged hit", "unplanned", "false alarm"]  # newest first
    assert "hit #5 on chest_link, peak force 744 N: no joint flagged it" in rows[1]
    assert "6.00 s" in rows[1]
    only = event_rows(EVENTS, hits, JOINTS, "unflagged hit")
    assert len(only) == 1 and "data-hit='5'" in only[0]  # not the one still pending
    assert all("data-hit" not in r for r in event_rows(EVENTS, hits, JOINTS, "unplanned"))
    assert "No hit has gone unflagged" in event_table(EVENTS, HITS, JOINTS, "unflagged hit")
    assert "C2 tracking error" in event_table(EVENTS, HITS, JOINTS)  # the letters' key
    assert "frontal chest hit" in rows[1]  # the reason, where it is the likely one
    wrist = {**unfelt, "link": "l_arm_wr_p_link"}
    (row,) = event_rows(EVENTS, [wrist], JOINTS, "unflagged hit")
    assert "no joint flagged it" in row and "chest" not in row


def test_banner_names_the_stop_its_joints_and_time():
    f = _frame(
        stop_latched=True,
        events=EVENTS,
        reaction={"latched": True, "stop": {"t": 5.012, "joints": ["r_arm_wr_p"]}},
    )
    b = banner_html(f, JOINTS)
    assert "data-state='stop'" in b and "PROTECTIVE STOP" in b and "position:fixed" in b
    assert "r_arm_wr_p (ID 21)" in b and "t = 5.01 s" in b and "event #2" in b
    held = _frame(
        reaction={"chains": {"right_arm": {"since": 5.0, "flagged": ["r_arm_wr_p"]}}},
        config={"hold_time": 1.0},
    )
    assert "data-state='hold'" in banner_html(held, JOINTS)
    cleared = _frame(t=12.0, reaction={"last_cleared": 11.0}, motion="teleop")
    assert "data-state='cleared'" in banner_html(cleared, JOINTS)
    # "holds its pose until a motion is started": gone once one is.
    moving = _frame(t=12.0, reaction={"last_cleared": 11.0}, motion="wave")
    assert banner_html(moving, JOINTS) == ""
    assert banner_html(_frame(), JOINTS) == ""


def test_health_against_the_target_rate():
    on = health_html({"cycle_hz": 124.8, "control_dt": 0.008, "compute_ms": {"median": 0.6}})
    assert "data-state='on rate'" in on and "target 125 Hz" in on
    behind = health_html({"cycle_hz": 90.0, "control_dt": 0.008})
    assert "far behind" in behind and "#c8102e" in behind
    assert "as fast as possible" in health_html({"cycle_hz": 900.0, "control_dt": 0.008,
                                                 "fast": True})  # fmt: skip
    # A replay: paused is not "far behind"; playing at 2× is on rate at 250 Hz.
    paused = {"cycle_hz": 0.4, "control_dt": 0.008, "replay": {"playing": False, "speed": 1.0}}
    assert "data-state='replay paused'" in health_html(paused)
    assert "#c8102e" not in health_html(paused)
    double = {"cycle_hz": 249.0, "control_dt": 0.008, "replay": {"playing": True, "speed": 2.0}}
    assert "data-state='on rate'" in health_html(double) and "target 250 Hz" in health_html(double)
    half = {"cycle_hz": 62.4, "control_dt": 0.008, "replay": {"playing": True, "speed": 0.5}}
    assert "data-state='on rate'" in health_html(half)
    # The mean rate holds but 2 % of the last minute's cycles overran: not "on rate".
    over = {"cycle_hz": 124.8, "control_dt": 0.008, "overruns_per_min": 150.0}
    assert "data-state='overrunning'" in health_html(over)
    assert "data-state='on rate'" in health_html({**over, "overruns_per_min": 30.0})


def test_the_overrun_rate_is_the_last_minutes_not_the_sessions(monkeypatch):
    from app import health

    clock = [1000.0]
    monkeypatch.setattr(health.time, "monotonic", lambda: clock[0])
    h = health.LoopHealth()
    for k in range(125 * 120):  # two minutes at 125 Hz, overruns in the first 30 s only
        t = 1000.0 + k * 0.008
        clock[0] = t
        h.record(t, 0.001, overrun=k < 125 * 30 and k % 12 == 0)
    snap = h.snapshot()
    assert snap["overruns"] == 313
    assert snap["overruns_per_min"] == 0.0  # none in the last minute
    clock[0] = 1000.0
    h2 = health.LoopHealth()
    for k in range(125 * 10):  # ten seconds from the start, one overrun a second
        h2.record(1000.0 + k * 0.008, 0.001, overrun=k % 125 == 0)
    clock[0] = 1010.0
    assert h2.snapshot()["overruns_per_min"] == pytest.approx(60.0)


def test_collector_pauses_are_timed_while_installed_and_shown_when_long(monkeypatch):
    import gc

    from app.health import GcPauses

    w = GcPauses()
    w.install()
    try:
        big = [[i] for i in range(200_000)]  # something for a full collection to traverse
        gc.collect()
        snap = w.snapshot()
        assert snap["collections"] >= 1 and snap["pause_ms_max"] > 0.0
        del big
    finally:
        w.uninstall()
    n = w.snapshot()["collections"]
    gc.collect()
    assert w.snapshot()["collections"] == n  # uninstalled: not counted

    # A snapshot never walks the frozen list (`gc.get_freeze_count`: 1-2 ms with the GIL
    # held; per 3D-view frame it slowed the loop from 125 to 60 Hz).
    def walk():
        raise AssertionError("walked the frozen list")

    monkeypatch.setattr(gc, "get_freeze_count", walk)
    assert w.snapshot()["frozen"] >= 0
    base = {"cycle_hz": 124.8, "control_dt": 0.008}
    assert "GC pause 90.0 ms" in health_html({**base, "gc": {"pause_ms_max": 90.0}})
    assert "GC pause" not in health_html({**base, "gc": {"pause_ms_max": 0.2}})


def test_planned_contact_is_never_red_and_held_links_are_tinted():
    c = LinkColorer(np.array([0, 1, 2]), 3, hold=3.0)
    flags = np.array([True, False, False])
    codes = c.states(
        0.0, np.zeros(3, bool), flags, planned=flags, fault=np.zeros(3, bool),
        held=np.array([False, True, False]),
    )  # fmt: skip
    assert [STATES[k] for k in codes] == ["planned_hit", "held", "normal"]
    assert PALETTE["planned_hit"] != PALETTE["collision"]
    assert PALETTE["planned"][0] < 150  # not a red


def test_settings_follow_detector_config_fields_and_options():
    fields = dict(detector_fields())
    assert set(fields) == {f.name for f in dataclasses.fields(DetectorConfig)}
    assert _kind(fields["fusion"]) == "choice"
    assert set(get_args(fields["fusion"])) == {"all", "any", "majority"}
    assert _kind(fields["window"]) == "int" and _kind(fields["scale"]) == "vector3"
    # A field this panel has no label for still gets an input from its type.
    assert _kind(Literal["a", "b"]) == "choice" and _kind(float) == "float"
    assert _kind(tuple[float, ...] | None) == "other"  # per-joint vectors: shown only
    for name in ("window", "hampel_window", "n_sigmas", "fill", "update", "fusion", "floor"):
        assert name in LABELS
    assert 2e-5 < count_lsb() < 3e-5  # rad per count of the coarsest encoder


def test_kept_marks_are_those_of_the_latest_collision():
    c = LinkColorer(np.array([0, 1, 2]), 3, hold=0.5)
    c.note(0.0, np.array([True, False, False]))
    c.sticky = True  # turning it on starts clean: the old mark is not brought back
    z = np.zeros(3, bool)
    assert not c.states(5.0, z, z, z, z).any()
    c.note(10.0, np.array([False, True, False]))
    c.note(10.3, np.array([False, False, True]))  # the same collision spreading
    assert list(c.states(60.0, z, z, z, z)) == [0, 5, 5]  # kept long after `hold`
    c.note(70.0, np.array([True, False, False]))  # a new hit replaces them
    assert list(c.states(80.0, z, z, z, z)) == [5, 0, 0]


def test_a_link_turns_orange_only_once_its_conditions_stay_violated():
    """The on-delay of `Attention`: single-cycle violations (torque-rate noise at rest)
    never colour a link; a violation held for `ATTENTION_DELAY` does, at any rate."""
    from web.colors import ATTENTION_DELAY, Attention

    att = Attention(2, dt=0.008)
    assert att.cycles == 3 and Attention(2, dt=0.001).cycles == round(ATTENTION_DELAY / 0.001)
    blip, none = np.array([[False, False, True], [False] * 3]), np.zeros((2, 3), bool)
    for _ in range(50):  # every other cycle: never three in a row
        assert not att.update(blip).any()
        assert not att.update(none).any()
    held = np.array([[True, False, False], [False, True, True]])
    got = [att.update(held).tolist() for _ in range(4)]
    assert got == [[False, False], [False, False], [True, True], [True, True]]
    assert not att.update(none).any()  # off at once
    c = LinkColorer(np.array([0, 1]), 2, hold=1.0)
    z = np.zeros(2, bool)
    assert [STATES[k] for k in c.states(0.0, np.array([True, False]), z, z, z)] == [
        "condition",
        "normal",
    ]


def test_decimal_settings_keep_their_decimals_in_the_panel(viser_server):
    """viser keeps a number input's initial type: an int 0 rounded 0.5 s to 0 s (and sent
    a typed 0.5 factor as 0, switching the adaptive limit off)."""
    from detector import DetectorConfig
    from web.panels.settings import SettingsPanel

    cfg = DetectorConfig(residual_adaptive=3.0, grace=0.15).to_dict()
    panel = SettingsPanel(viser_server.gui, None, None, cfg, disabled=True)  # type: ignore[arg-type]
    panel.sync(cfg, force=True)
    shown = {k: panel.settings[k].read() for k in ("residual_adaptive_window", "grace", "window")}
    assert shown == {"residual_adaptive_window": 0.5, "grace": 0.15, "window": 20}
    panel.settings["residual_adaptive_floor"].widgets[0].value = "0.25"  # as typed
    assert panel.settings["residual_adaptive_floor"].read() == 0.25
    assert panel.settings["window"].widgets[0].value == "20"
    assert panel.settings["scale"].read() == list(DetectorConfig(residual_adaptive=3.0).scale)


@pytest.mark.parametrize(
    ("typed", "kind", "value"),
    [("20", "int", 20), (" 25 ", "int", 25), ("1e2", "int", 100), ("1e9", "int", 10**9),
     ("0.25", "float", 0.25), ("1e-3", "float", 0.001), ("3", "float", 3.0)],
)  # fmt: skip
def test_a_typed_number_is_read_as_typed(typed, kind, value):
    from web.panels.common import parse_number

    got = parse_number(typed, kind)
    assert got == value and type(got) is type(value)


@pytest.mark.parametrize(
    ("typed", "kind", "problem"),
    [("2.5", "int", "whole number, got '2.5'"), ("2.5.5", "float", "'2.5.5' is not a number"),
     ("abc", "float", "'abc' is not a number"), ("NaN", "float", "finite number, got 'NaN'"),
     ("1e400", "float", "finite number"), ("", "int", "empty")],
)  # fmt: skip
def test_a_typed_non_number_is_refused_naming_what_was_typed(typed, kind, problem):
    from web.panels.common import parse_number

    with pytest.raises(ValueError, match=re.escape(problem)):
        parse_number(typed, kind)


def test_a_zero_outlier_limit_is_warned_of_beside_its_input(viser_server):
    from detector import DetectorConfig
    from web.panels.settings import SettingsPanel

    cfg = DetectorConfig().to_dict()
    panel = SettingsPanel(viser_server.gui, None, None, cfg, disabled=True)  # type: ignore[arg-type]
    panel.sync(cfg, force=True)
    warn = panel._warn["n_sigmas"]
    assert not warn.visible
    panel.sync(DetectorConfig(n_sigmas=0.0).to_dict(), force=True)
    assert warn.visible and "every torque sample" in warn.content
    panel.sync(cfg, force=True)
    assert not warn.visible
    panel.sync(DetectorConfig(n_sigmas=-0.0).to_dict(), force=True)  # JSON allows -0.0
    assert warn.visible


def test_the_torque_reading_is_warned_of_under_thresholds_fitted_on_the_servo_law(viser_server):
    from sim.robot import detector_calibration
    from web.panels.settings import SettingsPanel

    shipped = DetectorConfig(**detector_calibration(residual=True)).to_dict()
    assert shipped["residual_torque"] == "servo"
    panel = SettingsPanel(viser_server.gui, None, None, shipped, disabled=True)  # type: ignore[arg-type]
    panel.sync(shipped, force=True)
    warn = panel._warn["residual_torque"]
    assert not warn.visible
    panel.sync({**shipped, "residual_torque": "reading"}, force=True)
    assert warn.visible and "flag at rest" in warn.content


def test_the_plots_follow_the_hit_links_joint_of_a_chain_flagged_at_once(viser_server):
    from web.config import ViewerConfig
    from web.shared import SharedPanels

    panels = SharedPanels(viser_server.gui, JOINTS, ViewerConfig())
    chain = [
        {"id": jid, "t_first": 5.012, "conditions": [1, 1, 0], "planned": False}
        for jid in (5, 21, 27)  # the whole arm and the torso flag in one cycle, by ID
    ]
    hit_event = {**EVENTS[1], "event_id": 7, "joints": chain}
    panels.update(_frame(events=[hit_event], hits=HITS))
    assert panels._select.value == "21 r_arm_wr_p"  # the hit link's joint, not ID 5
    # No known hit (a real robot): the first joint of the first cycle.
    unknown = {**hit_event, "event_id": 8, "hit_id": None}
    panels.update(_frame(events=[unknown], hits=HITS))
    assert panels._select.value == "5 r_arm_sh_p2"
    # A joint flagged a cycle earlier than the hit link's stays first.
    early = [{**chain[2], "t_first": 5.004}, *chain[:2]]
    panels.update(_frame(events=[{**hit_event, "event_id": 9, "joints": early}], hits=HITS))
    assert panels._select.value == "27 torso_y"


def test_a_jump_from_the_wide_log_shows_its_event_number_in_the_plots_tab(viser_server):
    from web.config import ViewerConfig
    from web.shared import SharedPanels

    panels = SharedPanels(viser_server.gui, JOINTS, ViewerConfig())
    events = [{**EVENTS[1], "event_id": 7}, {**EVENTS[1], "event_id": 8}]
    panels.update(_frame(events=events, hits=HITS))
    assert panels.jump_to_event(8) is None  # as the wide log asks
    assert panels._event_no.value == 8 and "Frozen on event #8" in panels._plot_note.content
    assert panels.jump_to_event(99) == "event #99 is not in the log"
    assert panels._event_no.value == 8  # a miss leaves the field to the viewer


def test_a_chart_keeps_its_unit_while_the_signal_stays_readable_in_it(viser_server):
    from web.plots import JointPlots

    n = len(JOINTS)
    k = next(i for i, c in enumerate(CHARTS) if c.title.startswith("residual"))
    plots = JointPlots(viser_server.gui)
    units = []
    for step, r in enumerate((0.1, 0.8, 0.1, 12.0, 0.3, 0.001)):
        buf = SignalBuffer(8, n)
        for i in range(3):
            t = 10.0 + step + 0.008 * i
            buf.push(_frame(cycle=100 * step + i, t=t, residual=np.full(n, r),
                            residual_limit=np.full(n, r / 2)))  # fmt: skip
        plots.update(buf, 0, 10.0 + step - 1.0, 10.0 + step + 0.1)
        units.append(plots.units[k])
    # 0.1 N·m reads as 100 mN·m; a spike to 0.8 stays in mN·m (800), back to 0.1 too; 12 N·m
    # (12 000 mN·m) changes it, and it then stays N·m down to 0.3 but not to 1 mN·m.
    assert units == ["mN·m", "mN·m", "mN·m", "N·m", "N·m", "mN·m"]


def test_the_motion_line_says_when_joint_targets_hold_the_robot():
    assert motion_now("wave") == "**now:** wave"
    assert "holds the last joint targets" in motion_now("teleop")
    assert "cleared stop" in motion_now("teleop")
    assert motion_now(None) == "**now:** —"


def test_teleop_sliders_follow_the_targets_in_force_but_not_under_a_viewer(viser_server):
    """A slider left where it was set while a motion moved the joint made one nudge a
    1.5 rad swing: sliders show the desired positions, except one this viewer just moved."""
    import types

    from sim.model import build_model
    from web.panels.controls import FOLLOW_AFTER_S, ControlPanel

    backend = types.SimpleNamespace(
        joints=JOINTS, model=build_model(), set_targets=lambda targets: None
    )
    guard = lambda what, action, **kw: action() is None  # noqa: E731
    folder = viser_server.gui.add_folder("status")
    marks = types.SimpleNamespace(sticky=False, set_sticky=lambda v: None, clear=lambda: None)
    panel = ControlPanel(
        viser_server.gui, guard, backend, ("idle", "wave"), np.zeros(3), {}, folder, marks
    )
    q = np.array([-1.2, 0.4, 0.1])
    panel.follow(q, now=100.0)
    assert [s.value for s in panel.sliders] == pytest.approx(q)
    panel._touched[1] = 100.0  # this viewer moved the second slider at t = 100 s
    panel.follow(q + 0.3, now=100.5)
    assert [s.value for s in panel.sliders] == pytest.approx([-0.9, 0.4, 0.4])
    panel.follow(q + 0.3, now=100.0 + FOLLOW_AFTER_S)
    assert panel.sliders[1].value == pytest.approx(0.7)


def test_a_long_trial_lists_a_few_hit_markers_and_offers_them_all():
    from web.panels.replay import MARKERS_LISTED, marker_label, markers_text

    markers = [
        {"hit_id": k, "link": "l_arm_wr_p_link", "t": 10.0 * k, "contact": k != 3}
        for k in range(1, 244)
    ]
    text = markers_text(markers)
    assert text.startswith("hit markers (243):")
    assert text.count("\n- ") == MARKERS_LISTED and "(missed)" in text
    assert f"… and {243 - MARKERS_LISTED} more" in text
    assert marker_label(markers[1]) == "hit 2 · l_arm_wr_p_link @ 20.000 s"  # the picker's
    assert "more" not in markers_text(markers[:2])


def test_a_planned_joint_in_an_unplanned_event_is_not_marked_as_collided():
    """Declared contact on the wrist, then a hit there that the shoulder feels too: the
    event is unplanned, but the wrist's own flag is inside its declared contact."""
    from web.colors import EventWatcher

    w = EventWatcher([5, 21, 27])
    ev = {"event_id": 3, "planned": False, "joints": [
        {"id": 21, "t_first": 1.0, "planned": True},
        {"id": 5, "t_first": 1.0, "planned": False},
    ]}  # fmt: skip
    assert w.new_joints([ev]) == [0]  # the shoulder's column only
    later = {**ev, "joints": [*ev["joints"], {"id": 27, "t_first": 1.1, "planned": False}]}
    assert w.new_joints([later]) == [2]  # joints that join later, once
    assert w.new_joints([{**ev, "event_id": 4, "planned": True}]) == []
