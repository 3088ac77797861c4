"""A recording whose process is SIGKILLed mid-session: read back directly (everything up to
about a second before the kill), then mended by `jointguard recover` into an indexed file.
Bad files get a clear `RecordingError` naming the file and the problem."""

from __future__ import annotations

import json
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from recordings import NotJointguard, RecordingError, read_recording, recover
from recordings import schemas as S
from recordings.cdr import CdrWriter

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import sys, time
from pathlib import Path
from app.session import Session
from app.settings import AppSettings
s = Session(AppSettings(headless=True, record_dir=Path(sys.argv[1]))).start()
print("file", s.start_recording(sender="test")["file"], flush=True)
while True:
    print("t", s.t, flush=True)
    time.sleep(0.05)
"""


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    d = tmp_path_factory.mktemp("crash")
    p = subprocess.Popen([sys.executable, "-c", CHILD, str(d)], cwd=ROOT, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT)  # fmt: skip
    name, t_last, lines = None, 0.0, []
    deadline = time.monotonic() + 120
    try:
        for line in p.stdout:
            lines.append(line)
            if line.startswith("file "):
                name = line.split()[1]
            elif line.startswith("t ") and name:
                t_last = float(line.split()[1])
                if t_last >= 3.5:
                    break
            if time.monotonic() > deadline:
                break
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait(10)
    assert name and t_last >= 3.5, "".join(lines[-20:])
    return d / name, t_last


def test_a_killed_recording_reads_up_to_about_a_second_before_the_kill(killed):
    path, t_kill = killed
    with pytest.raises(Exception):  # noqa: B017 - the seeking reader needs the summary
        with open(path, "rb") as f:
            list(make_reader(f).iter_messages())
    rec = read_recording(path)
    assert not rec.complete and "unfinished" in rec.notes[0]
    # Everything up to the last flush: the kill came at or after t_kill (session time).
    assert rec.t[-1] >= t_kill - 1.5, (rec.t[-1], t_kill)
    assert rec.n_cycles > 100
    np.testing.assert_allclose(np.diff(rec.t), 0.008, atol=1e-9)  # no cycle missing inside
    assert rec.metadata["robot"] == "THORMANG3" and rec.settings["window"] == 20
    assert rec.qpos is not None and rec.flags is not None


def test_recover_writes_an_indexed_file_with_the_same_data(killed, tmp_path):
    path, _ = killed
    out = tmp_path / "mended.mcap"
    r = subprocess.run([sys.executable, "-m", "app.cli", "recover", str(path), "-o", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout and "cut" in r.stdout
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        n_states = sum(1 for _ in reader.iter_messages(topics=[S.TOPIC_STATES]))
    assert summary is not None and summary.chunk_indexes
    cut = read_recording(path)
    mended = read_recording(out)
    assert mended.complete and n_states >= cut.n_cycles == mended.n_cycles
    np.testing.assert_array_equal(mended.q, cut.q)
    np.testing.assert_array_equal(mended.flags, cut.flags)
    assert any("recovered from" in n for n in mended.notes)
    again = subprocess.run([sys.executable, "-m", "app.cli", "recover", str(path), "-o", str(out)],
                           cwd=ROOT, capture_output=True, text=True, timeout=120)  # fmt: skip
    assert again.returncode == 2 and "exists already" in again.stderr


# -- bad files ---------------------------------------------------------------------------------


def _ours(
    path: Path, states: list[bytes], events: list[bytes] = (), chunk_size: int = 1024 * 1024
) -> Path:
    """A small file laid out like ours, with the payloads given."""
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(S.JOINT_STATE_TYPE, "ros2msg", S.JOINT_STATE_SCHEMA.encode())
        js = w.register_channel(S.TOPIC_STATES, "cdr", sid)
        jc = w.register_channel(S.TOPIC_COMMANDS, "cdr", sid)
        esid = w.register_schema("e", "jsonschema", S.json_schema_bytes(S.TOPIC_EVENTS))
        ev = w.register_channel(S.TOPIC_EVENTS, "json", esid)
        w.add_metadata(S.METADATA_SESSION, {"format_version": "1", "robot": "r"})
        for k, b in enumerate(states):
            w.add_message(js, k, b, k)
            w.add_message(jc, k, b, k)
        for k, b in enumerate(events):
            w.add_message(ev, k, b, k)
        w.finish()
    return path


def _state(k: int) -> bytes:
    a = np.array([0.1 * k, 0.2])
    w = CdrWriter().stamp(8_000_000 * k).strings(("a", "b"))
    return w.array(a, "float64[]").array(a, "float64[]").array(a, "float64[]").tobytes()


def test_a_small_file_of_ours_reads(tmp_path):
    rec = read_recording(_ours(tmp_path / "ok.mcap", [_state(k) for k in range(1, 4)]))
    assert rec.n_cycles == 3 and [j.name for j in rec.joints] == ["a", "b"]
    assert rec.flags is None and any("no /detector" in n for n in rec.notes)


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        (b"", "empty file"),
        (b"hello, I am text\n", "not an MCAP file"),
        (b"\x89MCAP0\r\n", "cut short before any /joint_states"),
    ],
)
def test_bad_files_name_the_file_and_the_problem(tmp_path, content, problem):
    p = tmp_path / "bad.mcap"
    p.write_bytes(content)
    with pytest.raises(RecordingError, match=problem) as e:
        read_recording(p)
    assert str(p) in str(e.value) and isinstance(e.value, ValueError)


def test_a_truncated_file_reads_up_to_the_cut_or_says_it_has_nothing(tmp_path):
    full = _ours(tmp_path / "full.mcap", [_state(k) for k in range(1, 200)]).read_bytes()
    early = tmp_path / "early.mcap"
    early.write_bytes(full[:300])  # inside the schemas: before any message
    with pytest.raises(RecordingError, match="cut short"):
        read_recording(early)


def test_a_damaged_chunk_is_skipped_and_named_not_taken_for_a_cut(tmp_path):
    from mcap.reader import make_reader

    path = _ours(tmp_path / "d.mcap", [_state(k) for k in range(1, 400)], chunk_size=4096)
    with path.open("rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) >= 4
    mid = chunks[len(chunks) // 2]
    data = bytearray(path.read_bytes())
    a = mid.chunk_start_offset + mid.chunk_length // 2  # inside its compressed records
    data[a : a + 64] = bytes(64)
    path.write_bytes(bytes(data))
    rec = read_recording(path)
    assert 0 < rec.n_cycles < 399 and rec.t[-1] == pytest.approx(399 * 0.008)  # read past it
    note = next(n for n in rec.notes if "damaged" in n)
    assert "1 damaged part(s) skipped" in note and str(mid.chunk_start_offset) in note
    assert not any("unfinished" in n for n in rec.notes)


def test_missing_garbage_json_and_garbage_cdr(tmp_path):
    with pytest.raises(RecordingError, match="cannot open"):
        read_recording(tmp_path / "nope.mcap")
    bad_json = _ours(tmp_path / "j.mcap", [_state(1)], [b'{"event_id": 1,', b"{}"])
    with pytest.raises(RecordingError, match=r"/events: message at log time 0 ns is not JSON"):
        read_recording(bad_json)
    not_obj = _ours(tmp_path / "a.mcap", [_state(1)], [json.dumps([1, 2]).encode()])
    with pytest.raises(RecordingError, match="not a JSON object"):
        read_recording(not_obj)
    bad_cdr = _ours(tmp_path / "c.mcap", [_state(1), b"\x00\x01\x00\x00\x07"])
    with pytest.raises(RecordingError, match="/joint_states: a message does not decode"):
        read_recording(bad_cdr)


def test_a_foreign_mcap_is_not_ours(tmp_path):
    p = tmp_path / "bag.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="someone")
        sid = w.register_schema(S.JOINT_STATE_TYPE, "ros2msg", S.JOINT_STATE_SCHEMA.encode())
        ch = w.register_channel("/joint_states", "cdr", sid)
        w.add_message(ch, 1, _state(1), 1)
        w.finish()
    with pytest.raises(NotJointguard, match="not a jointguard recording"):
        read_recording(p)


def test_recover_refuses_what_it_cannot_mend(tmp_path):
    text = tmp_path / "t.mcap"
    text.write_text("no")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        recover(text)
    ok = _ours(tmp_path / "ok.mcap", [_state(1)])
    with pytest.raises(RecordingError, match="another file"):
        recover(ok, ok)
    res = recover(ok)  # a finished file is copied as it is
    assert res.cut is None and res.messages[S.TOPIC_STATES] == 1


def test_recover_command_exits_2_on_a_missing_file(tmp_path, capsys):
    from app.cli import main

    assert main(["recover", str(tmp_path / "gone.mcap")]) == 2
    assert "gone.mcap: cannot open" in capsys.readouterr().err


def test_recover_refuses_an_output_it_cannot_write_before_reading(tmp_path, capsys):
    from app.cli import main

    ok = _ours(tmp_path / "ok.mcap", [_state(1)])
    for out in (tmp_path / "no" / "x.mcap", tmp_path):
        assert main(["recover", str(ok), "-o", str(out)]) == 2
        err = capsys.readouterr().err
        assert str(out) in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok.mcap"]


def _chunks(path: Path) -> list:
    from mcap.reader import make_reader

    with path.open("rb") as f:
        return list(make_reader(f).get_summary().chunk_indexes)


@pytest.mark.parametrize("where", ["first", "middle"])
@pytest.mark.parametrize("finished", [True, False])
def test_a_broken_frame_loses_only_its_chunk(tmp_path, where, finished):
    """A chunk whose length field is garbage (framing, not data): the read goes on from
    the next intact chunk, from the summary's index in a finished file, else by search."""
    path = _ours(tmp_path / "f.mcap", [_state(k) for k in range(1, 400)], chunk_size=4096)
    chunks = _chunks(path)
    assert len(chunks) >= 4
    bad = chunks[0] if where == "first" else chunks[len(chunks) // 2]
    data = bytearray(path.read_bytes())
    if not finished:  # a killed writer's file: no data end, no summary
        last = chunks[-1]
        data = data[: last.chunk_start_offset + last.chunk_length]
    # The record's length (after its opcode): past the file's end, or into its middle.
    length = 2**40 if where == "middle" else bad.chunk_length // 3
    struct.pack_into("<Q", data, bad.chunk_start_offset + 1, length)
    path.write_bytes(bytes(data))
    if where == "first" and not finished:  # the channels were defined in the damaged chunk
        with pytest.raises(RecordingError, match=r"messages of channels defined in damaged"):
            read_recording(path)
        return
    rec = read_recording(path)
    assert rec.t[-1] == pytest.approx(399 * 0.008)  # read past the damage to the end
    assert rec.t[0] == pytest.approx(0.008) or where == "first"
    lost = 399 - rec.n_cycles
    assert 0 < lost < 399 // 3
    note = next(n for n in rec.notes if "damaged file:" in n)
    assert "damaged part(s) skipped" in note and f"at byte {bad.chunk_start_offset}" in note
    assert not any("read up to the damage" in n for n in rec.notes)
    assert any("unfinished" in n for n in rec.notes) == (not finished)  # the killed writer


def test_a_file_broken_after_its_last_chunk_still_reads_every_message(tmp_path):
    path = _ours(tmp_path / "g.mcap", [_state(k) for k in range(1, 200)], chunk_size=4096)
    last = _chunks(path)[-1]
    data = bytearray(path.read_bytes())
    end = last.chunk_start_offset + last.chunk_length  # the message indexes, data end, summary
    data[end : end + 9] = b"\xff" * 9
    path.write_bytes(bytes(data))
    rec = read_recording(path)
    assert rec.n_cycles == 199
    assert any("read up to the damage" in n for n in rec.notes)  # no data-end record read
