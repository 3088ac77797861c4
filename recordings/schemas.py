"""Topics, schemas and metadata keys of a jointguard MCAP recording (docs/spec/interfaces.md).

ROS 2 message definitions are written in the concatenated `ros2msg` form that
Foxglove and `mcap_ros2` read: the main definition, then every nested one after
a line of 80 `=` and `MSG: pkg/Type`. JSON topics carry a JSON Schema each.
"""

from __future__ import annotations

import json
from typing import Any

__all__ = [
    "ATTACHMENT_MODEL",
    "DETECTOR_SCHEMA",
    "DETECTOR_TYPE",
    "JOINT_STATE_SCHEMA",
    "JOINT_STATE_TYPE",
    "JSON_SCHEMAS",
    "METADATA_RECORDING",
    "METADATA_SESSION",
    "PROFILE",
    "QPOS_SCHEMA",
    "QPOS_TYPE",
    "TOPIC_COMMANDS",
    "TOPIC_CONTACTS",
    "TOPIC_DETECTOR",
    "TOPIC_EVENTS",
    "TOPIC_HITS",
    "TOPIC_OPERATOR",
    "TOPIC_QPOS",
    "TOPIC_SCENE",
    "TOPIC_STATES",
    "TOPIC_TF",
    "json_schema_bytes",
]

PROFILE = "ros2"  # the MCAP profile: ROS 2 CDR messages (plus json/protobuf topics)

TOPIC_STATES = "/joint_states"  # measured position, velocity, effort
TOPIC_COMMANDS = "/joint_commands"  # desired positions
TOPIC_DETECTOR = "/detector"  # the detector's output per cycle
TOPIC_EVENTS = "/events"
TOPIC_HITS = "/hits"
TOPIC_CONTACTS = "/contacts"  # robot-obstacle contacts with ground truth (GET /api/contacts)
TOPIC_OPERATOR = "/operator"
TOPIC_QPOS = "/mujoco/qpos"  # MuJoCo generalised positions (for drawing), decimated
TOPIC_TF = "/tf"  # foxglove.FrameTransforms: each link's pose in "world", decimated
TOPIC_SCENE = "/scene"  # foxglove.SceneUpdate: link geometry coloured by state

METADATA_SESSION = "session"
#: Written when a recording is finished: `cycles`, `first_cycle_ns`, `last_cycle_ns` (the
#: session times of its first and last control cycle; operator actions and events may
#: fall outside them).
METADATA_RECORDING = "recording"
ATTACHMENT_MODEL = "model.xml"  # the MuJoCo MJCF of the robot (media type application/xml)

_SEP = "=" * 80

_HEADER = """\
# Standard metadata for higher-level stamped data types.
builtin_interfaces/Time stamp
string frame_id"""

_TIME = """\
int32 sec
uint32 nanosec"""


def _concat(main: str, *nested: tuple[str, str]) -> str:
    parts = [main.rstrip("\n")]
    for name, text in nested:
        parts.append(f"{_SEP}\nMSG: {name}\n{text}")
    return "\n".join(parts) + "\n"


_NESTED = (("std_msgs/Header", _HEADER), ("builtin_interfaces/Time", _TIME))

JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
JOINT_STATE_SCHEMA = _concat(
    """\
std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort""",
    *_NESTED,
)

DETECTOR_TYPE = "jointguard_msgs/msg/DetectorState"
#: Per-joint arrays in `name` order; values/thresholds are the paper's (rad, rad, N·m/s).
DETECTOR_SCHEMA = _concat(
    """\
# The collision detector's output for one control cycle (jointguard).
std_msgs/Header header
bool ready
bool stop_latched
string[] name
int32[] id
float64[] position_change
float64[] tracking_error
float64[] torque_slope
float64[] mam
float64[] dp_max
float64[] s_max
bool[] position_condition
bool[] tracking_condition
bool[] torque_condition
bool[] collision
bool[] fault
bool[] planned
float64[] filtered_torque
float64[] excess_torque
float64[] residual
bool[] residual_flag
float64[] residual_limit""",
    *_NESTED,
)

QPOS_TYPE = "jointguard_msgs/msg/MujocoState"
QPOS_SCHEMA = _concat(
    """\
# MuJoCo generalised positions (model.nq) of the model in the model.xml attachment.
std_msgs/Header header
float64[] qpos""",
    *_NESTED,
)

_NUM = {"type": ["number", "null"]}
_EVENT_JOINT = {
    "type": "object",
    "properties": {
        "id": {"type": "integer"},
        "t_first": {"type": "number"},
        "conditions": {"type": "array", "items": {"type": "boolean"}},
        "residual": {"type": "boolean"},
        "planned": {"type": "boolean"},
    },
    "required": ["id", "t_first"],
}

JSON_SCHEMAS: dict[str, dict[str, Any]] = {
    TOPIC_EVENTS: {
        "title": "jointguard.CollisionEvent",
        "description": "A collision event as in GET /api/events; written again when it changes.",
        "type": "object",
        "properties": {
            "event_id": {"type": "integer"},
            "t_start": {"type": "number"},
            "t_end": _NUM,
            "open": {"type": "boolean"},
            "planned": {"type": "boolean"},
            "hit_id": {"type": ["integer", "null"]},
            "joints": {"type": "array", "items": _EVENT_JOINT},
        },
        "required": ["event_id", "t_start", "joints"],
    },
    TOPIC_HITS: {
        "title": "jointguard.Hit",
        "description": "A virtual mallet hit with ground truth as in GET /api/hits; written "
        "again while it changes.",
        "type": "object",
        "properties": {
            "hit_id": {"type": "integer"},
            "link": {"type": "string"},
            "status": {"type": "string"},
            "t_launch": _NUM,
            "t_contact": _NUM,
            "t_end": _NUM,
            "peak_force": _NUM,
            "impulse": _NUM,
            "event_id": {"type": ["integer", "null"]},
            "flagged": {"type": ["boolean", "null"]},
        },
        "required": ["hit_id", "link"],
    },
    TOPIC_CONTACTS: {
        "title": "jointguard.ObstacleContact",
        "description": "A robot-obstacle contact with ground truth as in GET /api/contacts "
        "(docs/obstacles.md); written again while it changes.",
        "type": "object",
        "properties": {
            "contact_id": {"type": "integer"},
            "obstacle_id": {"type": "integer"},
            "link": {"type": "string"},
            "region": {"type": "string"},
            "mount": {"type": "string"},
            "kind": {"type": "string"},
            "status": {"type": "string"},
            "t_contact": {"type": "number"},
            "t_end": _NUM,
            "duration": _NUM,
            "peak_force": {"type": "number"},
            "t_peak": _NUM,
            "point": {"type": "array", "items": {"type": "number"}},
            "impulse": {"type": "number"},
            "energy": {"type": "number"},
            "approach_speed": _NUM,
            "limit": {"type": "number"},
            "verdict": {"type": "string"},
            "t_reaction": _NUM,
            "t_stopped": _NUM,
            "event_id": {"type": ["integer", "null"]},
            "t_flag": _NUM,
            "reaction_latency": _NUM,
            "peak_after_flag_share": _NUM,
        },
        "required": ["contact_id", "obstacle_id", "link", "t_contact", "peak_force"],
    },
    TOPIC_OPERATOR: {
        "title": "jointguard.OperatorAction",
        "description": "One applied or refused operator command and who sent it.",
        "type": "object",
        "properties": {
            "t": {"type": "number"},
            "wall_time_ns": {"type": "integer"},
            "kind": {"type": "string"},
            "sender": {"type": "string"},
            "args": {"type": "object"},
            "ok": {"type": "boolean"},
            "result": {},
            "error": {"type": ["string", "null"]},
        },
        "required": ["t", "kind", "sender", "args", "ok"],
    },
}


def json_schema_bytes(topic: str) -> bytes:
    return json.dumps(JSON_SCHEMAS[topic], separators=(",", ":")).encode()
