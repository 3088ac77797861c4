"""The writer never makes the loop wait: with a disk that does not move, cycles beyond the
bounded queue are dropped and counted, and what was queued still lands in a valid file."""

from __future__ import annotations

import io
import threading
from types import SimpleNamespace

import numpy as np
import pytest

from detector import Detector, DetectorConfig
from recordings import RecordingWriter, SessionInfo, WriterConfig, read_recording

N = 5


def _cycles(count: int) -> list[SimpleNamespace]:
    """Real detector outputs on synthetic signals, shaped like `app.cycle.Cycle`."""
    rng = np.random.default_rng(1)
    det = Detector(DetectorConfig(), n_joints=N, joint_ids=range(1, N + 1))
    out = []
    for k in range(count):
        q = 0.01 * rng.normal(size=N)
        s = SimpleNamespace(q=q, qd=rng.normal(size=N), tau=rng.normal(size=N), q_des=q * 0.9,
                            qpos=None)  # fmt: skip
        o = det.step(s.q, s.qd, s.tau, s.q_des)
        out.append(SimpleNamespace(t=0.008 * (k + 1), index=k, wall_time=0.0, sample=s, out=o,
                                   planned=np.zeros(N, bool), stop_latched=False))  # fmt: skip
    return out


def _info() -> SessionInfo:
    joints = [SimpleNamespace(id=i + 1, name=f"j{i + 1}", link=f"l{i + 1}") for i in range(N)]
    return SessionInfo("test", joints, DetectorConfig().to_dict(), "0", 0.008, source="test")


class GatedFile(io.BytesIO):
    """A file whose writes wait for `gate`: a disk that has stopped."""

    def __init__(self, gate: threading.Event) -> None:
        super().__init__()
        self.gate = gate

    def write(self, b) -> int:
        self.gate.wait()
        return super().write(b)


class BrokenFile(io.BytesIO):
    def write(self, b) -> int:
        raise OSError(28, "No space left on device")


def test_a_stalled_disk_drops_and_counts_instead_of_blocking(tmp_path):
    gate = threading.Event()
    f = GatedFile(gate)
    w = RecordingWriter(f, _info(), WriterConfig(queue_cycles=50)).start()
    cycles = _cycles(300)
    accepted = [w.push(c) for c in cycles]  # would hang here if a push waited on the disk
    assert accepted == [True] * 50 + [False] * 250
    assert w.status()["dropped"] == 250 and w.status()["queued"] == 50
    gate.set()
    w.stop()
    assert w.join(30)
    st = w.status()
    assert st["complete"] and st["error"] is None and st["cycles"] == 50 and st["dropped"] == 250
    path = tmp_path / "x.mcap"
    path.write_bytes(f.getvalue())
    rec = read_recording(path)
    assert rec.complete and rec.n_cycles == 50
    np.testing.assert_allclose(rec.t, [c.t for c in cycles[:50]])
    np.testing.assert_array_equal(rec.q, [c.sample.q for c in cycles[:50]])
    assert [j.name for j in rec.joints] == [f"j{i + 1}" for i in range(N)]


def test_a_failing_disk_is_reported_and_the_caller_carries_on():
    w = RecordingWriter(BrokenFile(), _info()).start()
    assert w.join(10)
    st = w.status()
    assert not st["complete"] and "No space left" in st["error"]
    assert w.push(_cycles(1)[0]) is False  # refused quietly, never raises


def test_operator_actions_are_written_in_order(tmp_path):
    path = tmp_path / "ops.mcap"
    w = RecordingWriter(path, _info()).start()
    for k, c in enumerate(_cycles(20)):
        w.push(c)
        if k % 5 == 0:
            w.push_operator({"t": c.t, "kind": "motion", "sender": "test", "args": {"k": k},
                             "ok": True, "result": None, "error": None})  # fmt: skip
    w.close()
    rec = read_recording(path)
    assert [o["args"]["k"] for o in rec.operator] == [0, 5, 10, 15]
    assert rec.n_cycles == 20


def test_bad_writer_settings_are_refused():
    with pytest.raises(ValueError, match="queue_cycles"):
        WriterConfig(queue_cycles=0)
    with pytest.raises(ValueError, match="compression"):
        WriterConfig(compression="gzip")  # type: ignore[arg-type]


def test_a_session_whose_disk_stalls_runs_on_and_reports_the_drops(tmp_path, monkeypatch):
    from polling import wait_for

    from app.session import Session
    from app.settings import AppSettings

    gate = threading.Event()
    monkeypatch.setattr(RecordingWriter, "_open", lambda self: GatedFile(gate))
    s = Session(AppSettings(fast=True, headless=True, record_dir=tmp_path))
    s.recorder.cfg = WriterConfig(queue_cycles=20)
    with s:
        s.start_recording(sender="test")
        wait_for(lambda: s.health()["recording"]["dropped"] > 100, what="drops in health")
        t, cycles = s.t, s.health()["cycles"]
        wait_for(lambda: s.t > t + 1.0, what="the loop going on while the disk is stalled")
        assert s.health()["cycles"] > cycles and s.health()["recording"]["queued"] == 20
        gate.set()
        st = s.stop_recording(sender="test")
    assert st["complete"] and st["error"] is None
    assert st["dropped"] > 100 and st["cycles"] >= 20


def test_the_list_is_newest_first_within_a_second_too(tmp_path):
    from app.recorder import Recorder

    names = [
        "jointguard-20261214T101500Z.mcap",
        "jointguard-20261214T101500Z-2.mcap",
        "jointguard-20261214T101500Z-3.mcap",
        "jointguard-20261214T101459Z-10.mcap",
        "copied.mcap",
    ]
    for name in names:
        (tmp_path / name).write_bytes(b"")
    rec = Recorder(tmp_path, describe=lambda: None, settings=dict)  # type: ignore[arg-type,return-value]
    assert [e["name"] for e in rec.list()] == [
        "jointguard-20261214T101500Z-3.mcap",
        "jointguard-20261214T101500Z-2.mcap",
        "jointguard-20261214T101500Z.mcap",
        "jointguard-20261214T101459Z-10.mcap",
        "copied.mcap",
    ]


def test_a_recording_deleted_while_written_is_reported_not_complete(tmp_path):
    from polling import wait_for

    from app.session import Session
    from app.settings import AppSettings

    with Session(AppSettings(fast=True, headless=True, record_dir=tmp_path)) as s:
        first = s.start_recording(sender="test")["file"]
        wait_for(lambda: s.recording_status()["bytes"] > 0, what="a first flush")
        (tmp_path / first).unlink()
        wait_for(lambda: s.recording_status()["error"] is not None, what="the loss noticed")
        assert "deleted" in s.recording_status()["error"]
        st = s.stop_recording(sender="test")
    assert not st["complete"] and "deleted" in st["error"]
