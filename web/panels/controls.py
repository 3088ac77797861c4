"""Operator controls, per client: hit intensity, motions, joint sliders,
planned contact, reaction policy, protective-stop clear."""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any, get_args

import mujoco
import numpy as np
import viser

from sim import Intensity
from sim.config import MotionName

from ..protocol import JointMeta, MonitorBackend
from .common import Guard, from_user, parse_number

INTENSITIES: tuple[str, ...] = get_args(Intensity)  # the simulator's mallet presets
POLICIES = ("monitor", "hold", "stop")  # fallback when the backend does not list its own
DEFAULT_MOTIONS: tuple[str, ...] = get_args(MotionName)
FOLLOW_AFTER_S = 2.0  # s after a viewer's own slider move before it follows again
FOLLOW_TOL = 0.005  # rad: closer than this, a slider is not moved (half its step)


def motion_now(motion: str | None) -> str:
    """What the robot is doing, under the motion choice: the choice is what *Run this
    motion* starts and keeps its value when joint targets or a cleared stop take over."""
    if motion is None:
        return "**now:** —"
    if motion == "teleop":
        return "**now:** teleop (holds the last joint targets: sliders, API or a cleared stop)"
    return f"**now:** {motion}"


def parse_joints(text: str, joints: Sequence[JointMeta]) -> list[int]:
    """Joint IDs from "13, 11, r_arm_wr_y" (IDs or names); ValueError names the bad item."""
    by_name = {j.name: j.id for j in joints}
    ids = {j.id for j in joints}
    out: list[int] = []
    for item in (s.strip() for s in text.replace(";", ",").split(",")):
        if not item:
            continue
        if item in by_name:
            out.append(by_name[item])
        elif item.isdigit() and int(item) in ids:
            out.append(int(item))
        else:
            raise ValueError(f"unknown joint {item!r} (give IDs or names)")
    if not out:
        raise ValueError("no joints given")
    return out


def joint_limits(model: Any, joints: Sequence[JointMeta]) -> np.ndarray:
    """(n, 2) lower/upper in rad from the model: the servo's limits (its actuator's
    ctrlrange) where it has one, else the joint's range (±π when the model has none)."""
    out = np.tile([-np.pi, np.pi], (len(joints), 1))
    for i, j in enumerate(joints):
        aid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, j.name)
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j.name)
        if aid >= 0 and model.actuator_ctrllimited[aid]:
            out[i] = model.actuator_ctrlrange[aid]
        elif jid >= 0 and model.jnt_limited[jid]:
            out[i] = model.jnt_range[jid]
    return out


class ControlPanel:
    """The operator's controls for one client; all disabled while read-only.

    `status` is the (shared) container of the stop banner that receives the
    clear button; `marks` has `sticky`, `set_sticky(bool)` and `clear()` for the
    view's collision marks; `open_log()` opens the wide event log for this client."""

    def __init__(
        self,
        gui: viser.GuiApi,
        guard: Guard,
        backend: MonitorBackend,
        motions: Sequence[str],
        q_des: np.ndarray | None,
        config: Mapping[str, Any],
        status: Any,
        marks: Any,
        current_motion: str | None = None,
        policies: Sequence[str] = POLICIES,
        open_log: Any = None,
    ) -> None:
        self._guard, self._b = guard, backend
        joints = list(backend.joints)
        self._joints = joints
        self._policies = tuple(policies)
        self._policy_now = str(config.get("policy", "hold"))
        self.handles: list[Any] = []
        add = self.handles.append

        with status:  # next to the status lines, top of the panel
            self.clear = gui.add_button(
                "Clear protective stop",
                color="red",
                visible=False,
                hint="the robot keeps its pose until you start a motion",
            )

        def clear_stop(_: viser.GuiEvent) -> None:
            self._guard("Clear stop", self._b.clear_stop)

        self.clear.on_click(clear_stop)
        add(self.clear)

        if open_log is not None:
            log_btn = gui.add_button("Open the event log (wide)", hint="filter, jump to event")
            log_btn.on_click(lambda ev: open_log())
        gui.add_markdown("**Mallet**: click a link in the 3D view to hit it there.")
        self.intensity = gui.add_dropdown("hit intensity", INTENSITIES, initial_value="medium")
        add(self.intensity)
        self.sticky = gui.add_checkbox(
            "keep collision marks",
            bool(marks.sticky),
            hint="the latest collision's links stay red until 'Clear marks' or the next "
            "collision (for every viewer)",
        )

        def keep_marks(ev: viser.GuiEvent[viser.GuiCheckboxHandle]) -> None:
            if from_user(ev):
                self._guard("Keep marks", lambda: marks.set_sticky(ev.target.value), quiet=True)

        self.sticky.on_update(keep_marks)
        self.clear_marks = gui.add_button("Clear marks")

        def clear_marks(_: viser.GuiEvent) -> None:
            self._guard("Clear marks", marks.clear, quiet=True)

        self.clear_marks.on_click(clear_marks)
        self.labels = gui.add_checkbox(
            "label links (name · joint ID)",
            False,
            hint="names on the robot, for every viewer (the 3D view has no hover)",
        )

        def label_links(ev: viser.GuiEvent[viser.GuiCheckboxHandle]) -> None:
            if from_user(ev):
                getattr(marks, "set_labels", lambda _on: None)(bool(ev.target.value))

        self.labels.on_update(label_links)
        self.handles += [self.sticky, self.clear_marks]

        self.policy = gui.add_dropdown(
            "reaction policy",
            self._policies,
            initial_value=self._policy_now if self._policy_now in self._policies else None,
            hint="monitor: report only · hold: the hit chain holds · retract: it backs off "
            "along its path, then holds · stop: all hold, latched",
        )
        self.policy.on_update(self._policy)
        add(self.policy)

        first = current_motion if current_motion in motions else motions[0]
        self.motion = gui.add_dropdown("motion", tuple(motions), initial_value=first)
        self.motion_now = gui.add_markdown(motion_now(current_motion))
        self.run_motion = gui.add_button("Run this motion", hint="refused while a stop is latched")

        def run_motion(_: viser.GuiEvent) -> None:
            self._guard(
                f"Motion {self.motion.value}", lambda: self._b.set_motion(str(self.motion.value))
            )

        self.run_motion.on_click(run_motion)
        self.handles += [self.motion, self.run_motion]

        with gui.add_folder("Planned contact", expand_by_default=False):
            gui.add_markdown(
                "Declare where contact is expected: it is reported (teal), never held."
            )
            self.planned_joints = gui.add_text(
                "joints (e.g. 13, r_arm_wr_p)", "", hint="IDs or names, comma separated"
            )
            # Text, read by parse_number: a number input would turn "1e1" into 11.
            self.planned_dur = gui.add_text("duration (s)", "2.0")
            self.planned_go = gui.add_button("Declare expected contact")
            self.planned_go.on_click(self._planned)
        self.handles += [self.planned_joints, self.planned_dur, self.planned_go]

        limits = joint_limits(backend.model, joints)
        q0 = np.zeros(len(joints)) if q_des is None else np.asarray(q_des, float)
        self.sliders: list[viser.GuiSliderHandle[float]] = []
        with gui.add_folder("Joint targets (teleoperation)", expand_by_default=False):
            for i, j in enumerate(joints):
                lo, hi = (float(x) for x in limits[i])
                s = gui.add_slider(
                    f"{j.id} {j.name} (rad)", lo, hi, 0.01, float(np.clip(q0[i], lo, hi))
                )

                def target(ev: viser.GuiEvent, _i: int = i) -> None:
                    self._target(ev, _i)

                s.on_update(target)
                self.sliders.append(s)
        self.handles += self.sliders
        self._limits = limits
        self._touched = np.full(len(joints), -np.inf)  # monotonic s of a viewer's last move

    def _policy(self, ev: viser.GuiEvent) -> None:
        if from_user(ev):
            v = ev.target.value
            self._guard(
                f"Policy {v}",
                lambda: self._b.set_config({"policy": v}),
                on_error=lambda: setattr(self.policy, "value", self._policy_now),
            )

    def _target(self, ev: viser.GuiEvent, i: int) -> None:
        if from_user(ev):
            name, v = self._joints[i].name, float(ev.target.value)
            self._touched[i] = time.monotonic()

            def refused() -> None:  # show what is in force at the next `follow`
                self._touched[i] = -np.inf

            self._guard(
                f"Target {name}",
                lambda: self._b.set_targets({name: v}),
                quiet=True,
                on_error=refused,
            )

    def follow(self, q_des: np.ndarray, now: float) -> None:
        """Sliders show the desired positions `q_des` (n,) rad in force (a motion's, a
        hold's, another viewer's targets), so that a nudge moves a joint from where it
        is commanded, not from where the slider was left; a slider this viewer moved in
        the last `FOLLOW_AFTER_S` is left to it."""
        q = np.clip(np.asarray(q_des, float), self._limits[:, 0], self._limits[:, 1])
        for i, s in enumerate(self.sliders):
            if now - self._touched[i] >= FOLLOW_AFTER_S and abs(s.value - q[i]) > FOLLOW_TOL:
                s.value = float(q[i])  # type: ignore[misc]  # viser 1.1.1 typing: value setter

    def _planned(self, ev: viser.GuiEvent) -> None:
        def go() -> None:
            ids = parse_joints(self.planned_joints.value, self._joints)
            try:
                duration = float(parse_number(self.planned_dur.value, "float"))
            except ValueError as e:
                raise ValueError(f"duration: {e}") from None
            self._b.declare_planned(ids, duration)

        self._guard("Planned contact", go)

    def show_stop(self, latched: bool) -> None:
        self.clear.visible = latched

    def show_motion(self, motion: str | None) -> None:
        """The motion running now, however it was started (a preset's name; others, such
        as teleoperated targets, leave the choice as it is; the line under it says)."""
        self.motion_now.content = motion_now(motion)
        if motion in self.motion.options:
            self.motion.value = motion  # type: ignore[misc]  # viser 1.1.1 typing: value setter

    def sync(self, config: Mapping[str, Any]) -> None:
        if config.get("policy") in self._policies:
            self._policy_now = str(config["policy"])
            self.policy.value = self._policy_now  # type: ignore[misc]  # viser 1.1.1 typing: value setter

    def set_disabled(self, disabled: bool) -> None:
        for h in self.handles:
            h.disabled = disabled
