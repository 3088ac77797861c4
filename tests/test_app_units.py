"""The app's pure parts: settings, reaction policies, stream queues, input checks, CLI errors."""

from __future__ import annotations

import asyncio
import json
import types
from typing import Any

import numpy as np
import pytest

from app.cli import main
from app.errors import InvalidInput
from app.reaction import CHAINS, Reaction, chain_of
from app.settings import AppSettings, load_settings
from app.sinks import StreamHub
from app.sources import JointSpec
from app.validate import check_hit, check_planned, check_targets, hit_spec

NAMES = ["r_arm_sh_p1", "r_arm_wr_p", "l_arm_sh_p1", "r_leg_kn_p", "l_leg_an_r", "head_y"]
NAMES += ["torso_y"]


# -- settings ----------------------------------------------------------------------------------


def test_defaults_bind_localhost():
    s = AppSettings()
    assert (s.host, s.port, s.viser_port, s.policy, s.token) == (
        "127.0.0.1",
        8000,
        8080,
        "hold",
        None,
    )


def test_toml_env_and_flags_precedence(tmp_path):
    f = tmp_path / "jg.toml"
    f.write_text(
        '[app]\nport = 9001\npolicy = "stop"\n[detector]\nwindow = 30\n[events]\nquiet = 0.5\n'
    )
    s = load_settings(f, env={"JOINTGUARD_TOKEN": "from-env"}, policy="monitor", port=None)
    assert s.port == 9001  # file beats default; a flag not given (None) does not override
    assert s.policy == "monitor"  # flag beats file
    assert s.token == "from-env"
    assert dict(s.detector) == {"window": 30} and dict(s.events) == {"quiet": 0.5}
    assert load_settings(f, env={"JOINTGUARD_TOKEN": "e"}, token="flag").token == "flag"


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[app]\nprot = 1\n", "prot"),
        ("[detectr]\nwindow = 3\n", "detectr"),
        ('[app]\npolicy = "freeze"\n', "policy"),
        ("[app]\nport = 70000\n", "port"),
        ("[app\n", "TOML"),
    ],
)
def test_bad_config_file_names_the_problem(tmp_path, text, needle):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ValueError, match=needle):
        load_settings(f, env={})


def test_missing_config_file(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        load_settings(tmp_path / "nope.toml", env={})


# -- reaction ----------------------------------------------------------------------------------


def _flags(*names: str) -> np.ndarray:
    return np.array([n in names for n in NAMES])


def test_chains_from_names():
    assert [chain_of(n) for n in NAMES] == [
        "right_arm",
        "right_arm",
        "left_arm",
        "right_leg",
        "left_leg",
        "head",
        "torso",
    ]
    assert set(Reaction(NAMES, "hold", 1.0).chains) == set(CHAINS)
    with pytest.raises(ValueError, match="gripper"):
        chain_of("gripper")


def test_hold_holds_the_affected_chain_then_releases():
    r = Reaction(NAMES, "hold", hold_time=0.5)
    ch = r.update(1.0, _flags("r_arm_wr_p"))
    assert set(ch.hold) == {"r_arm_sh_p1", "r_arm_wr_p"} and ch.resume == ()
    assert set(np.array(NAMES)[r.held]) == {"r_arm_sh_p1", "r_arm_wr_p"}
    assert r.update(1.3, _flags()).hold == ()  # still inside hold_time: no change
    ch = r.update(1.6, _flags())
    assert set(ch.resume) == {"r_arm_sh_p1", "r_arm_wr_p"} and not r.held.any()


def test_monitor_never_holds():
    r = Reaction(NAMES, "monitor", hold_time=0.5)
    assert r.update(1.0, _flags(*NAMES)).hold == ()
    assert not r.held.any() and not r.latched


def test_stop_latches_until_cleared():
    r = Reaction(NAMES, "stop", hold_time=0.5)
    ch = r.update(1.0, _flags("head_y"))
    assert set(ch.hold) == set(NAMES) and r.latched
    r.update(50.0, _flags())
    assert r.held.all() and r.latched  # still latched long after the flag
    r.clear_stop()
    ch = r.update(50.1, _flags())
    assert set(ch.resume) == set(NAMES) and not r.held.any()


def test_switching_to_monitor_releases_holds():
    r = Reaction(NAMES, "hold", hold_time=5.0)
    r.update(1.0, _flags("head_y"))
    r.set_policy("monitor")
    assert r.update(1.1, _flags()).resume == ("head_y",)
    with pytest.raises(ValueError, match="policy"):
        r.set_policy("freeze")


# -- stream queues -----------------------------------------------------------------------------


def test_client_queue_every_nth_and_drops_oldest():
    async def run():
        hub = StreamHub(maxlen=4)
        q = hub.subscribe(every=3)
        for k in range(30):
            hub.on_cycle(types.SimpleNamespace(index=k))
        got = [(await q.get()).index for _ in range(4)]
        hub.unsubscribe(q)
        return got, q.dropped, await q.get(), hub.n_clients

    got, dropped, after, n = asyncio.run(run())
    assert got == [18, 21, 24, 27]  # every 3rd, only the newest 4 kept
    assert dropped == 6
    assert after is None and n == 0


def test_a_fast_loop_streams_at_most_the_cap_whatever_a_client_asks():
    async def run(dt, every):
        hub = StreamHub(maxlen=1000, dt=dt)
        q = hub.subscribe(every=every)
        for k in range(1000):
            hub.on_cycle(types.SimpleNamespace(index=k))
        n = len(q._items)
        hub.unsubscribe(q)
        return q.every, n

    assert asyncio.run(run(0.008, 1)) == (1, 1000)  # 125 Hz: every cycle
    assert asyncio.run(run(0.001, 1)) == (8, 125)  # 1 kHz: 125 a second
    assert asyncio.run(run(0.001, 20)) == (20, 50)  # asking for fewer is kept
    assert asyncio.run(run(0.002, 1))[0] == 4


def test_client_queue_wakes_a_waiting_consumer_from_another_thread():
    import threading

    async def run():
        hub = StreamHub()
        q = hub.subscribe()
        threading.Timer(0.05, hub.on_cycle, args=(types.SimpleNamespace(index=7),)).start()
        return (await asyncio.wait_for(q.get(), 5.0)).index

    assert asyncio.run(run()) == 7


# -- input checks ------------------------------------------------------------------------------

JOINTS = [
    JointSpec(13, "r_arm_wr_p", "r_arm_wr_p_link", "20W", -1.25, 1.25, 6.5),
    JointSpec(28, "head_y", "head_y_link", "20W", -1.57, 1.57, 6.5),
]
LINKS = ["r_arm_wr_p_link", "head_y_link"]


def _hit(**kw):
    link = kw.pop("link", "r_arm_wr_p_link")
    spec = hit_spec(link, **kw)
    check_hit(spec, LINKS, now=1.0)
    return spec


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"link": "nose_link"}, "link"),
        ({"intensity": "enormous"}, "intensity"),
        ({"speed": -1.0}, "speed"),
        ({"impulse": float("nan")}, "impulse"),
        ({"speed": 1.0, "impulse": 1.0}, "speed"),
        ({"point": [0, 1]}, "point"),
        ({"direction": [0, 0, 0]}, "direction"),
        ({"at": 0.5}, "at"),
        ({"mode": "laser"}, "mode"),
    ],
)
def test_bad_hits_name_the_field(kw, field):
    with pytest.raises(InvalidInput) as e:
        _hit(**kw)
    assert e.value.field == field and field in str(e.value)


def test_hit_defaults_to_medium_and_speed_overrides_intensity():
    assert _hit().intensity == "medium"
    args = _hit(intensity="hard", speed=2.0).sim_kwargs()
    assert args["intensity"] is None and args["speed"] == 2.0


def test_targets_and_planned_checks():
    assert check_targets(JOINTS, {"head_y": 0.5}) == {"head_y": 0.5}
    with pytest.raises(InvalidInput, match=r"targets\.head_y.*limits"):
        check_targets(JOINTS, {"head_y": 3.0})
    with pytest.raises(InvalidInput, match="neck"):
        check_targets(JOINTS, {"neck": 0.0})
    with pytest.raises(InvalidInput, match=r"targets\.head_y.*number"):
        check_targets(JOINTS, {"head_y": "0.5"})
    assert check_planned(JOINTS, [13, 28], 2.0) == [13, 28]
    with pytest.raises(InvalidInput, match=r"joints\[1\].*99"):
        check_planned(JOINTS, [13, 99], 2.0)
    with pytest.raises(InvalidInput, match="duration"):
        check_planned(JOINTS, [13], 0.0)


# -- command line ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["serve", "--replay", "x.mcap"], "x.mcap: no such file"),
        (["recover"], "the following arguments are required: FILE.mcap"),
        (["serve", "--port", "99999"], "port"),
        (["serve", "--policy", "freeze"], "policy"),
    ],
)
def test_cli_refuses_clearly(argv, needle, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    assert needle in capsys.readouterr().err


def test_cli_help_lists_the_options(capsys):
    with pytest.raises(SystemExit) as e:
        main(["serve", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for opt in ("--host", "--port", "--viser-port", "--config", "--seed", "--headless", "--fast"):
        assert opt in out
    assert "--token" in out and "--policy" in out


def test_state_json_encodes_joint_by_joint_the_same_object():
    from app.cycle import Cycle
    from app.sources import SourceCycle
    from detector import Detector

    n = 4
    rng = np.random.default_rng(3)
    det = Detector(n_joints=n)
    for _ in range(25):
        row = rng.normal(0, 0.1, (4, n))
        out = det.step(*row)
    q = row[0].copy()
    q[1] = np.nan  # a non-finite reading is null in the JSON
    joints = [JointSpec(i + 1, f"j{i}", f"link{i}", "H54", -1.0, 1.0, 2.0) for i in range(n)]
    c = Cycle(
        index=25, t=0.2, sample=SourceCycle(0.2, q, *row[1:]), out=out,
        planned=np.zeros(n, bool), held=np.array([True, False, False, False]),
        stop_latched=False, policy="hold", source="test", joints=joints,
    )  # fmt: skip
    text = c.state_json()
    assert json.loads(text) == c.state()
    assert json.loads(text)["joints"][1]["position"] is None
    assert [j["name"] for j in json.loads(text)["joints"]] == ["j0", "j1", "j2", "j3"]


def _event_log_with_one_event(t_flag: float):
    """An `EventLog` of three joints whose joint 1 flagged at `t_flag` (one cycle)."""
    from app.events import EventLog

    log = EventLog([0, 1, 2], {}, match_window=1.0, dt=0.008)

    def out(flag: bool) -> Any:  # the `StepOutput` fields `EventLog.update` reads
        col = np.array([False, flag, False])
        return types.SimpleNamespace(
            collision=col, conditions=np.tile(col[:, None], 3), residual_flag=np.zeros(3, bool)
        )

    t = 0.0
    while t < t_flag + 0.5:
        log.update(t, out(abs(t - t_flag) < 1e-9))
        t = round(t + 0.008, 6)
    return log


def test_a_hit_outcome_is_flagged_once_matched_and_unflagged_after_its_window():
    log = _event_log_with_one_event(t_flag=1.0)
    matched = {"hit_id": 1, "link": "a", "t_contact": 0.996, "peak_force": 300.0}
    unfelt = {"hit_id": 2, "link": "b", "t_contact": 3.0, "peak_force": 500.0}
    missed = {"hit_id": 3, "link": "c", "t_contact": None, "status": "missed"}
    log.refresh(1.2, [matched])  # the session refreshes as the flags come
    hits = [matched, unfelt, missed]
    log.refresh(3.5, hits)
    first = log.outcomes(3.5, hits)
    assert [(h["event_id"], h["flagged"]) for h in first] == [(1, True), (None, None), (None, None)]
    assert log.outcome_due == pytest.approx(3.0 + 1.0 + 0.5)  # match window + margin
    assert first[0] is not matched and matched.get("flagged") is None  # copies, not edits
    later = log.outcomes(4.5, first)
    assert [h["flagged"] for h in later] == [True, False, None]
    assert later[0] is first[0]  # unchanged outcome: the same object (no re-record)
    assert log.outcome_due == float("inf")
    # An event that has left the tracker's log keeps its hit flagged...
    log.snapshot = ({"event_id": 7, "hit_id": None},)
    assert log.outcomes(9.0, later)[0]["flagged"] is True
    # ...but an outcome that came with the hit (a replay's, recorded under other
    # settings) naming an event still in the log that is not its own is decided anew.
    log.snapshot = ({"event_id": 1, "hit_id": None},)
    assert log.outcomes(9.0, later)[0]["flagged"] is False


def test_hits_in_quick_succession_share_the_event_the_first_one_opened():
    """Hits 0.25 s apart on one link during one long event (joints first flag over the
    first second): the event is the first hit's, and every hit is flagged."""
    from app.events import EventLog

    log = EventLog([0, 1, 2], {}, match_window=1.0, dt=0.008)
    contacts = [1.0 + 0.25 * k for k in range(8)]
    t = 0.0
    while t < 4.0:
        flags = np.array([1.004 <= t < 3.0, 1.3 <= t < 3.0, 1.9 <= t < 3.0])
        out = types.SimpleNamespace(
            collision=flags, conditions=np.tile(flags[:, None], 3), residual_flag=np.zeros(3, bool)
        )
        log.update(t, out)
        t = round(t + 0.008, 6)
    hits = [{"hit_id": k + 1, "link": "a", "t_contact": tc} for k, tc in enumerate(contacts)]
    log.refresh(4.0, hits)
    assert [e["hit_id"] for e in log.snapshot] == [1]  # not the hit of a later first flag
    outcomes = log.outcomes(4.0, hits)
    assert [h["flagged"] for h in outcomes] == [True] * 8
    assert {h["event_id"] for h in outcomes} == {log.snapshot[0]["event_id"]}
    # A hit after the event closed is not covered by it.
    late = {"hit_id": 9, "link": "a", "t_contact": 3.2}
    assert log.outcomes(5.0, [late])[0]["flagged"] is False


def test_an_event_matched_before_the_newest_hit_was_known_goes_to_that_hit():
    log = _event_log_with_one_event(t_flag=2.0)
    older = {"hit_id": 1, "link": "a", "t_contact": 1.5}
    newest = {"hit_id": 2, "link": "a", "t_contact": 1.995}
    log.refresh(2.01, [older])  # the event opened before hit 2's contact was learnt
    assert log.snapshot[0]["hit_id"] == 1
    log.refresh(2.05, [older, newest])
    assert log.snapshot[0]["hit_id"] == 2
    assert [h["flagged"] for h in log.outcomes(3.6, [older, newest])] == [False, True]
