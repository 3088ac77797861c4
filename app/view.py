"""The 3D view's frame (`web.protocol.ViewFrame`) built from a published cycle.

Built on the viewer's thread when it asks (30-60 Hz), never on the loop's.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from app.cycle import Cycle
from web.protocol import ViewFrame

__all__ = ["view_frame"]

_NO_QPOS = np.zeros(0)


def view_frame(
    c: Cycle,
    events: Sequence[Mapping[str, Any]],
    hits: Sequence[Mapping[str, Any]],
    health: Mapping[str, Any],
    config: Mapping[str, Any],
    reaction: Mapping[str, Any] | None = None,
    obstacles: Sequence[Mapping[str, Any]] = (),
    contacts: Sequence[Mapping[str, Any]] = (),
    motion: str | None = None,
) -> ViewFrame:
    out, s = c.out, c.sample
    names = [j.name for j in c.joints]
    return ViewFrame(
        t=c.t,
        cycle=c.index,
        ready=bool(out.ready),
        qpos=s.qpos if s.qpos is not None else _NO_QPOS,
        q=s.q,
        qd=s.qd,
        tau=s.tau,
        q_des=s.q_des,
        tau_filtered=out.filtered_torque,
        residual=out.residual,
        residual_limit=out.residual_limit,
        values=out.values,
        thresholds=out.thresholds,
        conditions=out.conditions,
        attention=c.attention,
        collision=out.collision,
        fault=out.fault,
        planned=c.planned,
        ranges=out.ranges,
        excess_torque=out.excess_torque,
        stop_latched=c.stop_latched,
        held=frozenset(n for n, h in zip(names, c.held) if h),
        policy=c.policy,
        source=c.source,
        events=events,
        hits=hits,
        health=health,
        config=config,
        reaction=reaction or {},
        recorded_collision=getattr(s, "recorded_collision", None),
        t_recording=getattr(s, "t_recording", None),
        obstacles=obstacles,
        contacts=contacts,
        motion=motion,
    )
