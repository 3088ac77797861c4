"""`McapEncoder`: one MCAP file's channels and the encoding of cycles, actions, events and hits
into them (ROS 2 CDR with numpy, Foxglove protobuf, JSON). Used by the writer thread only."""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import IO, Any

import numpy as np

from . import schemas as S
from .cdr import CdrWriter
from .info import CycleLike, SessionInfo, WriterConfig, session_metadata, to_json, to_ns

__all__ = ["McapEncoder", "call_quietly"]

log = logging.getLogger(__name__)


class McapEncoder:
    """The mcap writer of one file with its channels; used by the writer thread only."""

    def __init__(self, f: IO[bytes], info: SessionInfo, cfg: WriterConfig, start_ns: int) -> None:
        from mcap.writer import CompressionType, Writer

        comp = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }
        self._f = f
        self.cfg = cfg
        self.w = w = Writer(f, chunk_size=cfg.chunk_size, compression=comp[cfg.compression])
        w.start(profile=S.PROFILE, library="jointguard")
        self.names = tuple(str(j.name) for j in info.joints)
        self.ids = np.array([int(j.id) for j in info.joints], dtype=np.int32)
        ros = {
            S.TOPIC_STATES: (S.JOINT_STATE_TYPE, S.JOINT_STATE_SCHEMA),
            S.TOPIC_COMMANDS: (S.JOINT_STATE_TYPE, S.JOINT_STATE_SCHEMA),
            S.TOPIC_DETECTOR: (S.DETECTOR_TYPE, S.DETECTOR_SCHEMA),
        }
        self.scene = None
        if info.model is not None:
            from .foxglove import RobotScene

            ros[S.TOPIC_QPOS] = (S.QPOS_TYPE, S.QPOS_SCHEMA)
            self.scene = RobotScene(info.model, [str(j.link) for j in info.joints])
        self.ch: dict[str, int] = {}
        schema_ids: dict[str, int] = {}
        for topic, (name, text) in ros.items():
            if name not in schema_ids:
                schema_ids[name] = w.register_schema(name, "ros2msg", text.encode())
            self.ch[topic] = w.register_channel(topic, "cdr", schema_ids[name])
        for topic in (S.TOPIC_EVENTS, S.TOPIC_HITS, S.TOPIC_OPERATOR, S.TOPIC_CONTACTS):
            sid = w.register_schema(
                S.JSON_SCHEMAS[topic]["title"], "jsonschema", S.json_schema_bytes(topic)
            )
            self.ch[topic] = w.register_channel(topic, "json", sid)
        if self.scene is not None:
            from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
            from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

            from .foxglove import descriptor_set

            for topic, cls in ((S.TOPIC_TF, FrameTransforms), (S.TOPIC_SCENE, SceneUpdate)):
                sid = w.register_schema(cls.DESCRIPTOR.full_name, "protobuf", descriptor_set(cls))
                self.ch[topic] = w.register_channel(topic, "protobuf", sid)
        w.add_metadata(S.METADATA_SESSION, session_metadata(info, start_ns, cfg.scene_hz))
        if info.model_xml:
            w.add_attachment(
                start_ns, start_ns, S.ATTACHMENT_MODEL, "application/xml", info.model_xml.encode()
            )
        w.flush()  # header, schemas, metadata and the model reach the disk at once
        self._every = max(1, round(1.0 / (cfg.scene_hz * float(info.control_dt))))
        self._hold_until = np.full(len(self.names), -np.inf)
        self._held = np.zeros(len(self.names), dtype=int)  # state codes shown in /scene
        self._last_codes: np.ndarray | None = None
        self._last_scene_t = -np.inf
        self._last_t_ns = 0
        self._first_t_ns: int | None = None
        self._n = 0

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        self.w.flush()

    def finish(self) -> None:
        first = self._first_t_ns if self._first_t_ns is not None else 0
        self.w.add_metadata(
            S.METADATA_RECORDING,
            {
                "cycles": str(self._n),
                "first_cycle_ns": str(first),
                "last_cycle_ns": str(self._last_t_ns if self._n else first),
            },
        )
        self.w.finish()
        self._f.flush()

    def _add(self, topic: str, t_ns: int, data: bytes, publish_ns: int | None = None) -> None:
        self.w.add_message(self.ch[topic], t_ns, data, t_ns if publish_ns is None else publish_ns)

    def write_cycle(self, c: CycleLike) -> None:
        t_ns = to_ns(c.t)
        self._last_t_ns = t_ns
        if self._first_t_ns is None:
            self._first_t_ns = t_ns
        pub = round(float(c.wall_time) * 1e9) if getattr(c, "wall_time", 0) else t_ns
        s, out = c.sample, c.out
        names = self.names
        states = (
            CdrWriter()
            .stamp(t_ns)
            .strings(names)
            .array(s.q, "float64[]")
            .array(s.qd, "float64[]")
            .array(s.tau, "float64[]")
        )
        self._add(S.TOPIC_STATES, t_ns, states.tobytes(), pub)
        empty = np.zeros(0)
        cmd = (
            CdrWriter()
            .stamp(t_ns)
            .strings(names)
            .array(s.q_des, "float64[]")
            .array(empty, "float64[]")
            .array(empty, "float64[]")
        )
        self._add(S.TOPIC_COMMANDS, t_ns, cmd.tobytes(), pub)
        values, thr = np.asarray(out.values), np.asarray(out.thresholds)
        cond = np.asarray(out.conditions, dtype=bool)
        collision = np.asarray(out.collision, dtype=bool)
        fault = np.asarray(out.fault, dtype=bool)
        planned = np.asarray(c.planned, dtype=bool)
        d = CdrWriter().stamp(t_ns).boolean(bool(out.ready)).boolean(bool(c.stop_latched))
        d.strings(names).array(self.ids, "int32[]")
        for k in range(3):
            d.array(values[:, k], "float64[]")
        for k in range(3):
            d.array(thr[:, k], "float64[]")
        for k in range(3):
            d.array(cond[:, k], "bool[]")
        d.array(collision, "bool[]").array(fault, "bool[]").array(planned, "bool[]")
        d.array(out.filtered_torque, "float64[]").array(out.excess_torque, "float64[]")
        d.array(out.residual, "float64[]")
        d.array(np.asarray(out.residual_flag, dtype=bool), "bool[]")
        d.array(out.residual_limit, "float64[]")
        self._add(S.TOPIC_DETECTOR, t_ns, d.tobytes(), pub)
        self._write_3d(c, t_ns, collision, planned, fault)
        self._n += 1

    def _write_3d(self, c: CycleLike, t_ns: int, collision, planned, fault) -> None:
        if self.scene is None:
            return
        # Each joint shows its strongest state until `flag_hold` s after its last flag, so
        # a one-cycle flag is not lost to the decimation and stays visible in playback.
        t = float(c.t)
        codes = np.where(fault, 3, np.where(collision, np.where(planned, 2, 1), 0))
        self._held[t > self._hold_until] = 0
        flagged = codes > 0
        if flagged.any():
            self._held[flagged] = np.maximum(self._held[flagged], codes[flagged])
            self._hold_until[flagged] = t + self.cfg.flag_hold
        if self._n % self._every:
            return
        qpos = getattr(c.sample, "qpos", None)
        if qpos is None:  # nothing to place the links with
            return
        q = np.asarray(qpos, dtype=float)
        self._add(S.TOPIC_QPOS, t_ns, CdrWriter().stamp(t_ns).array(q, "float64[]").tobytes())
        self._add(S.TOPIC_TF, t_ns, self.scene.transforms(q, t_ns))
        shown = self._held
        changed = self._last_codes is None or not np.array_equal(shown, self._last_codes)
        if changed or t - self._last_scene_t >= self.cfg.scene_refresh:
            self._add(S.TOPIC_SCENE, t_ns, self.scene.scene(self.scene.body_codes(shown), t_ns))
            self._last_codes, self._last_scene_t = shown.copy(), t

    def write_action(self, action: Any) -> None:
        d = action.to_dict() if hasattr(action, "to_dict") else dict(action)
        t_ns = to_ns(d.get("t", self._last_t_ns / 1e9))
        self._add(S.TOPIC_OPERATOR, t_ns, to_json(d))

    def baseline(self, events, hits) -> tuple[dict, dict]:
        """Objects finished before the recording began, which are not written; ones still
        changing then are written from here on."""
        known_e = {e["event_id"]: e for e in events if not e.get("open")}
        known_h = {h["hit_id"]: h for h in hits if h.get("status") in ("done", "missed")}
        return known_e, known_h

    def write_changes(self, topic: str, fn, known: dict, key: str) -> None:
        for obj in call_quietly(fn):
            k = obj.get(key)
            old = known.get(k)
            if old is obj or old == obj:
                continue
            known[k] = obj
            self._add(topic, self._last_t_ns, to_json(obj))


def call_quietly(fn) -> Sequence[Mapping[str, Any]]:
    if fn is None:
        return ()
    try:
        return fn()
    except Exception:
        log.exception("reading the session's state for the recording")
        return ()
