"""Replay in the monitor: transport commands checked for the session, and `ArraySource`.

The replay source itself is `recordings.replay.ReplaySource` (a `Recording` played
back); this module is the session's side of it: `replay_command` validates a
transport command on the caller's thread and gives the function the loop applies
(the session queues it as a "replay" command, so it lands in the operator log).
`ArraySource` replays joint arrays held in memory (tests, scripts).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from app.errors import InvalidInput, NotAvailable
from app.sources import JointSpec
from recordings.recording import RecordedJoint, Recording
from recordings.replay import (
    MAX_SPEED,
    MIN_SPEED,
    TRANSPORT_ACTIONS,
    ReplaySource,
    check_speed,
)

__all__ = [
    "ArraySource",
    "add_bag_arguments",
    "add_replay_arguments",
    "open_replay",
    "replay_command",
    "replay_source",
]


def add_bag_arguments(p: argparse.ArgumentParser) -> None:
    """Topic options for robot bags (serve --replay, evaluate)."""
    p.add_argument(
        "--state-topic", default=None, metavar="TOPIC", help="measured JointState topic of a bag"
    )
    p.add_argument(
        "--desired-topic",
        default=None,
        metavar="TOPIC",
        help="desired positions of a bag: JointState or JointTrajectoryControllerState",
    )


def add_replay_arguments(p: argparse.ArgumentParser) -> None:
    """`serve --replay FILE [--speed X] [--loop] [--paused] [--model FILE.xml]` and topics."""
    p.add_argument(
        "--replay",
        type=Path,
        default=None,
        metavar="FILE",
        help="replay a recording (ours .mcap) or a robot bag (.bag, .db3, .mcap, bag directory)",
    )
    p.add_argument(
        "--speed",
        default=None,
        metavar="X",
        help=f"replay speed, {MIN_SPEED}..{MAX_SPEED:g} x real time, or 'max' (default 1)",
    )
    p.add_argument("--loop", action="store_true", help="loop the replay")
    p.add_argument("--paused", action="store_true", help="start the replay paused")
    p.add_argument(
        "--model", type=Path, default=None, metavar="FILE.xml", help="MuJoCo model to draw it"
    )
    add_bag_arguments(p)


def open_replay(args: argparse.Namespace) -> ReplaySource:
    """The replay source `serve --replay` asks for; ValueError naming the problem."""
    from recordings.bags import BagConfig
    from recordings.loader import load_model, read_any

    speed = 1.0 if args.speed is None else args.speed
    if speed == "max":
        speed = math.inf
    else:
        try:  # "inf" or "nan" spelled out: say "max" (check_speed names any other problem)
            spelled = not math.isfinite(float(speed))
        except (TypeError, ValueError):
            spelled = False
        if spelled:
            raise ValueError(f"speed: {speed!r} is not a speed ('max' plays as fast as possible)")
        speed = check_speed(speed)
    rec = read_any(args.replay, BagConfig(args.state_topic, args.desired_topic))
    model = load_model(rec, args.model)
    links: tuple[str, ...] = ()
    if model is not None and rec.robot == "THORMANG3" and args.model is None:
        from sim.robot import LINKS

        links = tuple(LINKS)  # the robot's links, not the simulator's props
    elif model is not None:
        import mujoco

        names = (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(model.nbody))
        links = tuple(n for n in names if n and n != "world")
    return ReplaySource(
        rec, speed=speed, loop=args.loop, playing=not args.paused, model=model, links=links
    )


def replay_source(source: Any) -> ReplaySource:
    """`source` as a replay, or `NotAvailable` (HTTP 409) naming what it is."""
    if not isinstance(source, ReplaySource):
        kind = getattr(source, "kind", type(source).__name__)
        raise NotAvailable(f"replay controls need a replay; this session's source is {kind!r}")
    return source


def replay_command(
    source: Any,
    action: str,
    *,
    t: float | None = None,
    speed: float | str | None = None,
    loop: bool | None = None,
) -> tuple[dict[str, Any], Callable[[], None]]:
    """Check a transport command; `(args, apply)` where `apply()` runs it on the loop thread.

    `speed` is a number (`MIN_SPEED`..`MAX_SPEED`) or "max"; `t` s of the recording's clock
    (`seek` only). Raises `NotAvailable` (not a replay) or `InvalidInput` naming the field.
    """
    src = replay_source(source)
    if action not in TRANSPORT_ACTIONS:
        raise InvalidInput(
            "action", f"must be one of {', '.join(TRANSPORT_ACTIONS)}, got {action!r:.40}"
        )
    x = None
    if speed is not None:
        try:
            x = check_speed(math.inf if speed == "max" else float(speed))
        except ValueError as e:
            raise InvalidInput("speed", str(e).removeprefix("speed: ")) from None
    seek_t: float | None = None
    if action == "seek":
        status = src.status()
        lo, hi = status["start"], status["end"]
        if t is None or not (isinstance(t, int | float) and math.isfinite(t)) or not lo <= t <= hi:
            raise InvalidInput(
                "t", f"seek needs a time within the recording, {lo:g}..{hi:g} s, got {t!r}"
            )
        seek_t = float(t)
    elif t is not None:
        raise InvalidInput("t", f"only 'seek' takes a time (action {action!r})")

    def apply() -> None:
        if x is not None:
            src.set_speed(x)
        if loop is not None:
            src.set_loop(loop)
        if action == "play":
            src.play()
        elif action == "pause":
            src.pause()
        elif action == "step":
            src.step()
        elif action == "seek" and seek_t is not None:
            src.seek(seek_t)

    args: dict[str, Any] = {"action": action}
    for key, value in (("t", t), ("speed", speed), ("loop", loop)):
        if value is not None:
            args[key] = value
    return args, apply


class ArraySource(ReplaySource):
    """Replays `(T, n)` arrays of position (rad), velocity (rad/s), torque (N·m) and desired
    position (rad) at times `t` `(T,)` (s), once or in a loop, at real time (`speed` 1).

    `qpos` `(T, model.nq)` is optional (for drawing). Looping shifts the clock so that
    session time keeps increasing.
    """

    def __init__(
        self,
        joints: Sequence[JointSpec],
        t: np.ndarray,
        q: np.ndarray,
        qd: np.ndarray,
        tau: np.ndarray,
        q_des: np.ndarray,
        *,
        qpos: np.ndarray | None = None,
        model: Any = None,
        links: Sequence[str] = (),
        loop: bool = False,
        robot: str = "THORMANG3",
    ) -> None:
        t = np.asarray(t, dtype=float)
        if t.ndim != 1 or len(t) < 2 or np.any(np.diff(t) <= 0):
            raise ValueError("t must be an increasing (T,) array with T >= 2")
        rec = Recording(
            path="<memory>",
            robot=robot,
            joints=tuple(
                RecordedJoint(j.id, j.name, j.link, j.servo, j.lower, j.upper, j.velocity)
                for j in joints
            ),
            t=t,
            q=np.asarray(q, dtype=float),
            qd=np.asarray(qd, dtype=float),
            tau=np.asarray(tau, dtype=float),
            q_des=np.asarray(q_des, dtype=float),
            qpos=None if qpos is None else np.asarray(qpos, dtype=float),
        )
        super().__init__(rec, loop=loop, model=model, links=links)
