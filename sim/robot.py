"""Static description of the THORMANG3-class humanoid, usable without building a model.

Everything here comes from ``sim/data/thormang3_joints.csv`` (a copy of the shared
THORMANG3 table, ROBOTIS, BSD) and the servo figures of the robot README.

- :data:`JOINTS`: the 29 actuated joints in ascending THORMANG3 ID (1..29). This is the
  order of every per-joint array the simulator produces (``Simulator.joints``).
- :data:`LINKS`: every link of the description (name -> :class:`LinkInfo`), root first.
- :data:`SERVO_CLASSES`: the 20 W / 100 W / 200 W servo classes and the figures the
  simulated servo uses (gains, torque limit, encoder and current resolution).

Frames and units: link frames as in the URDF (x forward, y left, z up in the default
pose), metres, radians, kilograms, N·m.
"""

from __future__ import annotations

import csv
import functools
import math
import re
import tomllib
from dataclasses import dataclass
from importlib import resources
from typing import Any, Literal

from detector import signal_settings

ServoClassName = Literal["20W", "100W", "200W"]

ROBOT_NAME = "THORMANG3"
ROOT_LINK = "pelvis_link"
TOTAL_MASS = 43.7  # kg, the description's total (README)


@dataclass(frozen=True)
class ServoClass:
    """One servo class and the simulated servo built from it.

    ``resolution``: encoder pulses per output revolution. ``torque_lsb``: N·m per unit of the
    current reading (current unit times torque constant). ``kp`` (N·m/rad), ``kv``
    (N·m·s/rad): the servo's position loop. ``armature`` (kg·m²): reflected rotor inertia
    (rotor inertia times gear ratio squared). ``damping`` (N·m·s/rad): gearbox losses (dry
    friction is left out: its constraint rows cost a third of the physics time).
    """

    name: ServoClassName
    models: tuple[str, ...]
    torque_limit: float
    speed: float  # no-load speed, rad/s
    resolution: int
    torque_lsb: float
    kp: float
    kv: float
    armature: float
    damping: float

    @property
    def position_lsb(self) -> float:
        """Encoder quantum in rad."""
        return 2.0 * math.pi / self.resolution

    @property
    def velocity_lsb(self) -> float:
        """Velocity quantum in rad/s: 1 rev/min of the motor divided by the gear ratio
        (Dynamixel PRO: 0.00199234 rev/min per unit for the 501,923 pulse/rev models)."""
        return (2.0 * math.pi / 60.0) / (self.resolution / 1000.0)


def _rpm(v: float) -> float:
    return v * 2.0 * math.pi / 60.0


# Current units: 33000/2048 mA (H54), 8250/2048 mA (H42); torque constants estimated from the
# continuous torque and current of each model (about 4.8, 4.5 and 3.9 N·m/A at the output).
SERVO_CLASSES: dict[str, ServoClass] = {
    "200W": ServoClass(
        name="200W",
        models=("H54-200-S500-R", "H54-200-B500-R"),
        torque_limit=44.7,
        speed=_rpm(33.1),
        resolution=501_923,
        torque_lsb=0.0161 * 4.8,
        kp=2000.0,
        kv=40.0,
        armature=0.8,
        damping=1.0,
    ),
    "100W": ServoClass(
        name="100W",
        models=("H54-100-S500-R",),
        torque_limit=25.0,
        speed=_rpm(33.0),
        resolution=501_923,
        torque_lsb=0.0161 * 4.5,
        kp=1000.0,
        kv=20.0,
        armature=0.45,
        damping=0.5,
    ),
    "20W": ServoClass(
        name="20W",
        models=("H42-20-S300-R",),
        torque_limit=5.5,
        speed=_rpm(30.0),
        resolution=303_750,
        torque_lsb=0.00403 * 3.9,
        kp=120.0,
        kv=2.0,
        armature=0.04,
        damping=0.05,
    ),
}

_MODEL_TO_CLASS = {m: c.name for c in SERVO_CLASSES.values() for m in c.models}


@dataclass(frozen=True)
class Box:
    """A collision box of a link: full edge lengths ``size`` (3,), pose in the link frame."""

    size: tuple[float, float, float]
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]


@dataclass(frozen=True)
class LinkInfo:
    """A link of the description: the joint that attaches it to ``parent`` and its body."""

    name: str
    parent: str | None
    joint: str | None  # the CSV joint name attaching it (None for the root)
    joint_type: Literal["revolute", "fixed", "root"]
    origin_xyz: tuple[float, float, float]
    origin_rpy: tuple[float, float, float]
    mass: float
    com: tuple[float, float, float]
    boxes: tuple[Box, ...]


@dataclass(frozen=True)
class JointInfo:
    """An actuated joint: THORMANG3 ``id``, ``name``, the ``link`` it moves, its ``servo`` class.

    ``lower``/``upper`` in rad, ``velocity`` limit in rad/s, ``axis`` (3,) in the link frame.
    """

    id: int
    name: str
    link: str
    parent: str
    servo: ServoClassName
    servo_model: str
    lower: float
    upper: float
    velocity: float
    axis: tuple[float, float, float]

    @property
    def servo_class(self) -> ServoClass:
        return SERVO_CLASSES[self.servo]

    def to_dict(self) -> dict:
        return {
            "id": self.id,
            "name": self.name,
            "link": self.link,
            "servo": self.servo,
            "servo_model": self.servo_model,
            "limits": [self.lower, self.upper],
            "velocity": self.velocity,
        }


def _vec(text: str) -> tuple[float, float, float]:
    vals = tuple(float(v) for v in text.split())
    if len(vals) != 3:
        raise ValueError(f"expected 3 numbers, got {text!r}")
    return vals[0], vals[1], vals[2]


_BOX = re.compile(r"box\[([^\]]+)\]\s*xyz\(([^)]+)\)\s*rpy\(([^)]+)\)")

# Links whose shape the description gives only as a mesh, or not at all: stand-ins named in
# the README (wrist roll: a small box around the H42 servo; head: a ~0.1 m box for the
# sensor head) and servo housings for the hip roll and ankle pitch links, which carry a
# servo's mass but list no shape.
_EXTRA_BOXES: dict[str, tuple[Box, ...]] = {
    "r_arm_wr_r_link": (Box((0.06, 0.045, 0.08), (0.035, 0.0, 0.0), (0.0, 0.0, 0.0)),),
    "l_arm_wr_r_link": (Box((0.06, 0.045, 0.08), (0.035, 0.0, 0.0), (0.0, 0.0, 0.0)),),
    "head_p_link": (Box((0.1, 0.12, 0.1), (0.0, 0.045, 0.07), (0.0, 0.0, 0.0)),),
    "r_leg_hip_r_link": (Box((0.09, 0.054, 0.054), (-0.05, 0.0, 0.0), (0.0, 0.0, 0.0)),),
    "l_leg_hip_r_link": (Box((0.09, 0.054, 0.054), (-0.05, 0.0, 0.0), (0.0, 0.0, 0.0)),),
    "r_leg_an_p_link": (Box((0.09, 0.054, 0.054), (-0.01, 0.033, 0.0), (0.0, 0.0, 0.0)),),
    "l_leg_an_p_link": (Box((0.09, 0.054, 0.054), (-0.01, -0.033, 0.0), (0.0, 0.0, 0.0)),),
}


def _parse_boxes(text: str, link: str) -> tuple[Box, ...]:
    boxes = []
    for m in _BOX.finditer(text or ""):
        x, y, z = _vec(m.group(1))
        size = (abs(x), abs(y), abs(z))  # one CSV row has a negative edge
        boxes.append(Box(size, _vec(m.group(2)), _vec(m.group(3))))
    return tuple(boxes) + _EXTRA_BOXES.get(link, ())


def _load() -> tuple[dict[str, LinkInfo], tuple[JointInfo, ...]]:
    text = resources.files("sim").joinpath("data/thormang3_joints.csv").read_text()
    rows = list(csv.DictReader(text.splitlines()))
    links: dict[str, LinkInfo] = {
        ROOT_LINK: LinkInfo(
            name=ROOT_LINK,
            parent=None,
            joint=None,
            joint_type="root",
            origin_xyz=(0.0, 0.0, 0.0),
            origin_rpy=(0.0, 0.0, 0.0),
            mass=6.869,
            com=(0.011, 0.0, 0.060),
            boxes=(Box((0.2, 0.25, 0.174), (0.01, 0.0, 0.072), (0.0, 0.0, 0.0)),),
        )
    }
    joints = []
    pending = list(rows)
    while pending:  # rows may list a child before its parent: attach in tree order
        progressed = False
        for row in list(pending):
            if row["parent"] not in links:
                continue
            pending.remove(row)
            progressed = True
            actuated = bool(row["id"].strip())
            links[row["child"]] = LinkInfo(
                name=row["child"],
                parent=row["parent"],
                joint=row["joint"],
                # *_ft joints are revolute with zero range: sensor mounts, treated as fixed.
                joint_type="revolute" if actuated else "fixed",
                origin_xyz=_vec(row["origin_xyz"]),
                origin_rpy=_vec(row["origin_rpy"]),
                mass=float(row["child_mass"] or 0.0),
                com=_vec(row["child_com"]) if row["child_com"].strip() else (0.0, 0.0, 0.0),
                boxes=_parse_boxes(row["child_collision"], row["child"]),
            )
            if actuated:
                joints.append(
                    JointInfo(
                        id=int(row["id"]),
                        name=row["joint"],
                        link=row["child"],
                        parent=row["parent"],
                        servo=_MODEL_TO_CLASS[row["servo"]],
                        servo_model=row["servo"],
                        lower=float(row["lower"]),
                        upper=float(row["upper"]),
                        velocity=float(row["velocity"]),
                        axis=_vec(row["axis"]),
                    )
                )
        if not progressed:
            raise ValueError(f"joint table: orphan rows {[r['joint'] for r in pending]}")
    return links, tuple(sorted(joints, key=lambda j: j.id))


LINKS, JOINTS = _load()
JOINT_NAMES: tuple[str, ...] = tuple(j.name for j in JOINTS)
JOINT_IDS: tuple[int, ...] = tuple(j.id for j in JOINTS)
_BY_NAME = {j.name: j for j in JOINTS}
_BY_ID = {j.id: j for j in JOINTS}
_BY_LINK = {j.link: j for j in JOINTS}


def joint_by_name(name: str) -> JointInfo:
    """The joint called ``name`` (e.g. ``"r_arm_wr_p"``); ValueError if there is none."""
    try:
        return _BY_NAME[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown joint name {name!r}; known: {', '.join(JOINT_NAMES)}") from None


def joint_by_id(joint_id: int) -> JointInfo:
    """The joint with THORMANG3 ID ``joint_id`` (1..29); ValueError if there is none."""
    try:
        return _BY_ID[int(joint_id)]
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"unknown joint id {joint_id!r}; known: 1..29") from None


def joint_by_link(link: str) -> JointInfo | None:
    """The joint that moves ``link``, or None for a link fixed to its parent."""
    return _BY_LINK.get(link)


def index_of(names_or_ids) -> list[int]:
    """Positions in :data:`JOINTS` order of the given joint names or IDs."""
    if isinstance(names_or_ids, str | int):
        names_or_ids = [names_or_ids]
    out = []
    for key in names_or_ids:
        info = joint_by_id(key) if isinstance(key, int) else joint_by_name(key)
        out.append(JOINT_IDS.index(info.id))
    return out


def chain_links(link: str) -> list[str]:
    """``link`` and its ancestors up to the root, child first."""
    if link not in LINKS:
        raise ValueError(f"unknown link {link!r}")
    out = [link]
    parent = LINKS[link].parent
    while parent is not None:
        out.append(parent)
        parent = LINKS[parent].parent
    return out


def chain_joint_ids(link: str) -> list[int]:
    """IDs of the actuated joints between ``link`` and the root, nearest ``link`` first."""
    out = []
    for name in chain_links(link):
        j = _BY_LINK.get(name)
        if j is not None:
            out.append(j.id)
    return out


#: The legs' joints (hip yaw to ankle roll, both sides): the stance legs of a standing robot.
LEG_JOINT_IDS: frozenset[int] = frozenset(j.id for j in JOINTS if "_leg_" in j.name)


def load_path_ids(link: str, standing: bool) -> frozenset[int]:
    """Joints a force on ``link`` loads: its chain to the pelvis, plus both stance legs
    when the robot stands free (``SimConfig(mounted=False)``); ValueError on unknown link."""
    ids = frozenset(chain_joint_ids(link))
    return ids | LEG_JOINT_IDS if standing else ids


def proximal_joint_id(link: str) -> int | None:
    """The joint nearest a contact on ``link`` (the one moving it, or the first actuated
    joint towards the pelvis); None for the pelvis."""
    ids = chain_joint_ids(link)
    return ids[0] if ids else None


# The pose the robot holds when idle (rad; joints not named are at 0): arms hanging slightly
# away from the body, forearms forward, legs straight.
DEFAULT_POSE: dict[str, float] = {
    "r_arm_sh_r": -1.2,
    "l_arm_sh_r": 1.2,
    "r_arm_el_y": 0.0,
    "l_arm_el_y": 0.0,
}


#: N·m/s: condition 3's floor, a torque step of 5 counts of the finest current sensor (the
#: 20 W servos', 0.016 N·m) within one 8 ms cycle. A servo pinned at its torque limit while
#: it moves fast reads a constant torque: its window's slope threshold drops to zero and a
#: count's flicker would satisfy condition 3.
TORQUE_STEP_FLOOR = 5 * min(s.torque_lsb for s in SERVO_CLASSES.values()) / 0.008


def detector_calibration(mounted: bool = True, *, residual: bool = False) -> dict[str, Any]:
    """The simulator's detector settings: the winner of the quality campaign
    (``python -m bench.quality --ship``, docs/reports/quality-latest.md), as
    ``DetectorConfig`` fields on top of the paper's preset, for the mounted or the
    free-standing robot (``sim/data/detector-{mounted,standing}.toml``).

    The winner, ``mode = "either"``, flags a joint when the command-aware conditions or the
    momentum residual do. ``residual=True`` gives all of it: what the live monitor runs on
    the simulator, which computes the residual's model terms (``sim.dynamics``) each cycle.
    ``residual=False`` (for a detector fed signals only) gives its conditions part:

    - ``floor``: a position change or tracking error must exceed 2.5 counts of the
      coarsest encoder (the 20 W servos'): at rest the encoders flicker by one count; a
      torque slope must exceed ``TORQUE_STEP_FLOOR``.
    - ``condition1 = "tracking"``: condition 1 on the change of the tracking error, which
      a commanded acceleration does not move and an impact does.
    - ``update = "sliding"``, ``scale``: thresholds follow the motion every cycle, with a
      margin fitted on the campaign's calibration runs (seeds < 100).
    - ``fusion = "majority"``: two of the three conditions.
    - ``grace``: 0.15 s after a commanded change (new target, hold, resume) the joint's
      own flag is silent and every joint's thresholds are doubled, so that a reaction
      cannot feed itself.

    The residual part: the observer of ``jointguard calibrate`` (servo-lag terms, glitch
    gate) integrating the fitted servo law's torque rather than the quantised reading
    (``residual_torque = "servo"``), and per-joint thresholds, 1.5 × that residual's
    largest contact-free value on the campaign's calibration runs, lowered outside a grace
    to 3 × a joint's largest residual of the last 0.5 s (``residual_adaptive``, at least
    0.1 N·m).
    """
    return dict(_shipped(mounted)) if residual else signal_settings(_shipped(mounted))


@functools.cache
def _shipped(mounted: bool) -> dict[str, Any]:
    name = f"detector-{'mounted' if mounted else 'standing'}.toml"
    with resources.files("sim").joinpath("data", name).open("rb") as f:
        table = tomllib.load(f)["detector"]
    return {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
