"""detector.scoring on constructed cases: hits, misses, false alarms, propagation."""

import math

import numpy as np
import pytest

from detector.scoring import HitTruth, ScoringConfig, event_onsets, score_run, summarize

DT = 0.008
IDS = np.array([1, 3, 5, 27, 28])  # right arm (1, 3, 5), torso, head yaw


def _flags(t_len=2000):
    t = DT * np.arange(1, t_len + 1)
    return t, np.zeros((t_len, len(IDS)), dtype=bool)


def _at(t, seconds):
    return int(np.searchsorted(t, seconds - 1e-9))


def _hit(tc, intensity="hard", observable=True, path=(1, 3, 5, 27), proximal=5, hid=1):
    return HitTruth(hid, tc, intensity, observable, frozenset(path), proximal, "r_arm", "idle")


def test_a_known_hit_is_detected_with_its_latency_and_isolation():
    t, f = _flags()
    k = _at(t, 5.016)
    f[k, 2] = True  # joint 5, proximal, 16 ms after contact
    f[k + 1, 3] = True  # torso one cycle later
    run = score_run(t, f, IDS, [_hit(5.0)])
    (r,) = run.hits
    assert r.detected and r.latency == pytest.approx(t[k] - 5.0)
    assert r.proximal_flagged and r.first_on_path
    assert r.flagged_ids == (5, 27)
    assert run.false_alarms == 0


def test_a_flag_after_detect_within_is_a_miss_but_not_a_false_alarm():
    t, f = _flags()
    f[_at(t, 5.2), 0] = True  # 0.2 s after contact: too late to detect, still the hit's
    run = score_run(t, f, IDS, [_hit(5.0)])
    assert not run.hits[0].detected and run.hits[0].latency is None
    assert run.false_alarms == 0


def test_flags_off_the_load_path_are_propagation_not_detection_nor_false_alarm():
    t, f = _flags()
    f[_at(t, 5.008), 4] = True  # head yaw: not on the right arm's load path
    run = score_run(t, f, IDS, [_hit(5.0)])
    assert not run.hits[0].detected
    assert not run.hits[0].first_on_path
    assert run.false_alarms == 0


def test_a_known_false_alarm_far_from_any_hit():
    t, f = _flags()
    f[_at(t, 5.008), 2] = True
    f[_at(t, 9.0) : _at(t, 9.1), 3] = True  # one event of 0.1 s, 3 s after the hit window
    f[_at(t, 9.2), 0] = True  # within quiet 0.3 s: the same event
    f[_at(t, 12.0), 4] = True  # a second event
    run = score_run(t, f, IDS, [_hit(5.0)])
    assert run.false_alarms == 2
    assert run.false_alarm_times[0] == pytest.approx(t[_at(t, 9.0)])
    # The hit's window (lead + 1 s) is not clear time.
    assert run.clear_duration == pytest.approx(run.duration - 1.008)


def test_a_miss_and_an_unobservable_hit_in_the_summary():
    t, f = _flags()
    f[_at(t, 2.008), 1] = True  # hard hit at 2 s detected
    runs = [
        score_run(
            t,
            f,
            IDS,
            [
                _hit(2.0, hid=1),
                _hit(6.0, "light", hid=2),
                _hit(10.0, "medium", observable=False, hid=3),
            ],
        )
    ]
    s = summarize(runs)
    assert s.counts == {"hard": 1, "light": 1}  # the unobservable one is not counted
    assert s.recall == {"hard": 1.0, "light": 0.0}
    assert s.unobservable == 1 and s.unobservable_flagged == 0
    assert s.latency_median == pytest.approx(t[_at(t, 2.008)] - 2.0)
    assert s.false_alarms == 0
    assert s.proximal_rate == 0.0  # joint 3 flagged, not the proximal joint 5
    assert s.first_on_path_rate == 1.0


def test_false_alarm_rate_per_group_and_excluded_spans():
    t, f = _flags(7500)  # 60 s
    f[_at(t, 10.0), 0] = True
    f[_at(t, 30.0), 0] = True  # inside the excluded span (a self-contact)
    a = score_run(t, f, IDS, [], group="wave", exclude=[(29.5, 30.5)])
    b = score_run(t, np.zeros_like(f), IDS, [], group="idle")
    s = summarize([a, b])
    assert a.false_alarms == 1
    assert s.fa_by_group == {"wave": 1, "idle": 0}
    assert s.fa_per_minute_by_group["wave"] == pytest.approx(1 / (59.0 / 60.0))
    assert s.false_alarms_per_minute == pytest.approx(1 / (119.0 / 60.0))


def test_missed_mallets_are_skipped_and_no_hits_gives_nan_latency():
    t, f = _flags(100)
    run = score_run(t, f, IDS, [_hit(None)])
    assert run.hits == ()
    s = summarize([run])
    assert math.isnan(s.latency_median) and s.recall == {}


def test_event_onsets_group_like_the_event_tracker():
    t = DT * np.arange(1, 201)
    flag = np.zeros(200, dtype=bool)
    flag[[10, 20, 80, 81, 150]] = True  # 10→20: 0.08 s apart (same); 20→80: 0.48 s (new)
    assert event_onsets(t, flag, 0.3).tolist() == [10, 80, 150]


def test_bad_input_is_refused():
    t, f = _flags(10)
    with pytest.raises(ValueError, match="joint_ids"):
        score_run(t, f, IDS[:3], [])
    with pytest.raises(ValueError, match="increasing"):
        score_run(t[::-1], f, IDS, [])
    with pytest.raises(ValueError, match="detect_within"):
        ScoringConfig(detect_within=-1)


def test_event_onsets_match_the_event_tracker_on_random_flags():
    from detector import EventConfig, EventTracker

    rng = np.random.default_rng(5)
    t = DT * np.arange(1, 3001)
    flags = rng.random((3000, 2)) < 0.01
    tracker = EventTracker(EventConfig(quiet=0.3), joint_ids=[1, 2])
    for k in range(len(t)):
        tracker.update(float(t[k]), flags[k], np.zeros((2, 3), dtype=bool))
    starts = [e.t_start for e in tracker.events]
    assert t[event_onsets(t, flags.any(axis=1), 0.3)].tolist() == starts
