"""Any recording file into a `Recording`, and the robot model to draw it with.

    rec = read_any("session-2026-12-13T17-02-00.mcap")    # ours (A1's reader)
    rec = read_any("trial.bag")                           # a robot bag (recordings.bags)
    model = load_model(rec, "other_robot.xml")            # or None: no 3D view

A directory, `.bag` or `.db3` is a robot bag. An `.mcap` is ours when our reader
takes it (it holds the `session` metadata), else it is read as a ROS 2 bag in
MCAP (`NotJointguard` from our reader). Our file, broken, gives our reader's error.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .bags import BagConfig, Progress, is_bag, read_bag
from .errors import NotJointguard, RecordingError
from .recording import Recording

__all__ = ["load_model", "read_any"]


def read_any(
    path: str | Path, bag: BagConfig | None = None, progress: Progress | None = None
) -> Recording:
    """Read one recording; `RecordingError` naming the file and the problem."""
    p = Path(path)
    if not p.exists():
        raise RecordingError(p, "no such file or directory")
    if is_bag(p):
        return read_bag(p, bag, progress)
    if p.suffix != ".mcap":
        raise RecordingError(
            p,
            "not a recording: expected a jointguard .mcap, a ROS 1 .bag, a ROS 2 .db3/.mcap "
            "or a ROS 2 bag directory",
        )
    from .reader import read_recording

    try:
        return read_recording(p)
    except NotJointguard:  # readable MCAP, not ours: a ROS 2 bag in MCAP
        return read_bag(p, bag, progress)


def load_model(recording: Recording, model_file: str | Path | None = None) -> Any:
    """The `mujoco.MjModel` to draw `recording`: `model_file` (MJCF XML) when given, else the
    model a recording of ours carries (`metadata["model_xml"]`), else our THORMANG3 for its
    bags, else None (the monitor runs without a 3D view). ValueError naming the file when
    the model does not load."""
    if model_file is not None:
        import mujoco

        try:
            return mujoco.MjModel.from_xml_path(str(model_file))
        except Exception as e:  # mujoco raises ValueError with the parser's message
            raise ValueError(f"--model {model_file}: not a loadable MuJoCo model: {e}") from None
    xml = recording.metadata.get("model_xml")
    if isinstance(xml, str) and xml:
        import mujoco

        try:
            return mujoco.MjModel.from_xml_string(xml)
        except Exception as e:
            raise ValueError(f"{recording.path}: its robot model does not load: {e}") from None
    if recording.robot == "THORMANG3":
        import sim

        return sim.build_model(sim.SimConfig())
    return None
