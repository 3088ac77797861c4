"""Collision events from per-cycle flags."""

import numpy as np
import pytest

from detector import EventConfig, EventTracker

IDS = [9, 11, 13, 29]


def _flags(*cols):
    c = np.zeros(len(IDS), dtype=bool)
    c[list(cols)] = True
    return c


def _bits(n=4):
    b = np.zeros((n, 3), dtype=bool)
    b[:, 0] = True
    b[:, 2] = True
    return b


def _feed(tracker, script, dt=0.008, t0=0.0):
    """script: list of column tuples flagged per cycle."""
    changed = []
    for i, cols in enumerate(script):
        changed += tracker.update(t0 + i * dt, _flags(*cols), _bits())
    return changed


def test_event_opens_collects_and_closes_after_quiet():
    tr = EventTracker(EventConfig(quiet=0.1), IDS)
    script = [()] * 5 + [(2,)] * 3 + [(0, 2)] * 2 + [()] * 5 + [(1,)] + [()] * 20
    changed = _feed(tr, script)
    (ev,) = tr.events
    assert ev.event_id == 1
    assert ev.t_start == pytest.approx(5 * 0.008)
    assert [(j.id, round(j.t_first / 0.008)) for j in ev.joints] == [(13, 5), (9, 8), (11, 15)]
    assert ev.joints[0].conditions == (True, False, True)
    assert ev.t_end == pytest.approx(15 * 0.008)  # last flag; closed 0.1 s later
    assert not ev.open and not ev.planned
    assert [e.event_id for e in changed] == [1, 1]  # opened, then closed
    d = ev.to_dict()
    assert d["joints"][0] == {
        "id": 13,
        "t_first": 0.04,
        "conditions": [True, False, True],
        "residual": False,
        "planned": False,
    }
    assert d["open"] is False and d["hit_id"] is None


def test_an_event_joint_says_whether_the_residual_flagged_it():
    tr = EventTracker(EventConfig(quiet=0.1), IDS)
    none = np.zeros((4, 3), dtype=bool)
    # Joint 9 by the residual alone (no condition), then joint 11 by its conditions.
    tr.update(0.0, np.array([True, False, False, False]), none, np.array([1, 0, 0, 0], bool))
    cond = none.copy()
    cond[1] = True
    tr.update(0.008, np.array([True, True, False, False]), cond, np.zeros(4, bool))
    first, second = tr.events[0].joints
    assert (first.id, first.residual, first.conditions) == (9, True, (False, False, False))
    assert (second.id, second.residual) == (11, False)
    assert tr.events[0].to_dict()["joints"][0]["residual"] is True


def test_a_second_impact_after_quiet_is_a_new_event():
    tr = EventTracker(EventConfig(quiet=0.05), IDS)
    _feed(tr, [(0,)] + [()] * 10 + [(0, 3)] + [()] * 2)
    assert [e.event_id for e in tr.events] == [1, 2]
    assert tr.events[1].joint_ids == [9, 29] and tr.events[1].open
    assert tr.open_event is tr.events[1]
    assert [e.event_id for e in tr.since(0.05)] == [2]


def test_planned_contact_marks_the_event_planned():
    tr = EventTracker(EventConfig(quiet=0.05), IDS)
    tr.declare_planned([9, 11], 0.0, 0.5)
    assert tr.planned_mask(0.2).tolist() == [True, True, False, False]
    assert not tr.planned_mask(0.6).any()
    _feed(tr, [(0, 1)] + [()] * 10)
    assert tr.events[0].planned
    # Outside its time, or on another joint, contact is not planned.
    _feed(tr, [(0, 2)] + [()] * 10, t0=0.3)
    _feed(tr, [(0,)] + [()] * 10, t0=1.0)
    assert [e.planned for e in tr.events] == [True, False, False]
    assert [j.planned for j in tr.events[1].joints] == [True, False]


@pytest.mark.parametrize(
    ("ids", "t0", "t1", "match"),
    [([], 0, 1, "at least one"), ([5], 0, 1, "unknown joint"), ([9], 2, 1, "t_start <= t_end")],
)
def test_declare_planned_rejects_bad_input(ids, t0, t1, match):
    tr = EventTracker(EventConfig(), IDS)
    with pytest.raises(ValueError, match=match):
        tr.declare_planned(ids, t0, t1)
    assert tr.planned_contacts == []


def test_config_validation():
    with pytest.raises(ValueError, match="quiet"):
        EventConfig(quiet=-1)
    with pytest.raises(ValueError, match="max_events"):
        EventConfig(max_events=0)
    tr = EventTracker(EventConfig(quiet=0.0, max_events=3), IDS)
    _feed(tr, [(0,), ()] * 10)
    assert [e.event_id for e in tr.events] == [8, 9, 10]  # oldest dropped
