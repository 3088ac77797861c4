"""Our numpy CDR packing is byte-identical to `mcap_ros2`'s encoder, and decodes back."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic

from recordings import schemas as S
from recordings.cdr import CdrError, CdrWriter, decode_fields, decode_many

JS_ENC = serialize_dynamic(S.JOINT_STATE_TYPE, S.JOINT_STATE_SCHEMA)[S.JOINT_STATE_TYPE]
JS_DEC = generate_dynamic(S.JOINT_STATE_TYPE, S.JOINT_STATE_SCHEMA)[S.JOINT_STATE_TYPE]
DET_ENC = serialize_dynamic(S.DETECTOR_TYPE, S.DETECTOR_SCHEMA)[S.DETECTOR_TYPE]
Q_ENC = serialize_dynamic(S.QPOS_TYPE, S.QPOS_SCHEMA)[S.QPOS_TYPE]

names_st = st.lists(st.text(alphabet="abcdefghij_0123456789", max_size=12), max_size=8)
floats = st.floats(allow_nan=False, allow_infinity=False, width=64)


def _header(t_ns: int, frame: str) -> dict:
    sec, nsec = divmod(t_ns, 10**9)
    return {"stamp": {"sec": sec, "nanosec": nsec}, "frame_id": frame}


@settings(max_examples=60, deadline=None)
@given(
    names=names_st,
    t_ns=st.integers(0, 2**31 * 10**9 - 1),
    frame=st.text(alphabet="xyz/", max_size=7),
    data=st.data(),
)
def test_joint_state_is_byte_identical(names, t_ns, frame, data):
    n = len(names)
    arrays = [
        np.array(data.draw(st.lists(floats, min_size=k, max_size=k)), dtype=float)
        for k in (n, data.draw(st.sampled_from([0, n])), data.draw(st.sampled_from([0, n])))
    ]
    mine = CdrWriter().stamp(t_ns, frame).strings(tuple(names))
    for a in arrays:
        mine.array(a, "float64[]")
    ref = JS_ENC(
        {
            "header": _header(t_ns, frame),
            "name": list(names),
            "position": arrays[0].tolist(),
            "velocity": arrays[1].tolist(),
            "effort": arrays[2].tolist(),
        }
    )
    assert mine.tobytes() == ref
    back = JS_DEC(ref)
    assert back.name == list(names) and list(back.position) == arrays[0].tolist()
    stamp, got_names, *got = decode_fields(ref, ["string[]", *["float64[]"] * 3])
    assert stamp == t_ns and got_names == list(names)
    for a, b in zip(arrays, got):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("n", [1, 3, 29])
def test_detector_state_is_byte_identical(n):
    rng = np.random.default_rng(n)
    names = tuple(f"joint_{i}" * (1 + i % 3) for i in range(n))
    ids = np.arange(1, n + 1, dtype=np.int32)
    floats6 = [rng.normal(size=n) for _ in range(6)]
    bools6 = [rng.random(n) < 0.5 for _ in range(6)]
    extra = [rng.normal(size=n), rng.normal(size=n)]
    residual = [rng.normal(size=n), rng.random(n) < 0.5, rng.random(n)]
    w = CdrWriter().stamp(123_456_789_012).boolean(True).boolean(False).strings(names)
    w.array(ids, "int32[]")
    for a in floats6:
        w.array(a, "float64[]")
    for b in bools6:
        w.array(b, "bool[]")
    for a in extra:
        w.array(a, "float64[]")
    w.array(residual[0], "float64[]").array(residual[1], "bool[]")
    w.array(residual[2], "float64[]")
    keys = ["position_change", "tracking_error", "torque_slope", "mam", "dp_max", "s_max"]
    bkeys = ["position_condition", "tracking_condition", "torque_condition", "collision",
             "fault", "planned"]  # fmt: skip
    msg = {"header": _header(123_456_789_012, ""), "ready": True, "stop_latched": False,
           "name": list(names), "id": ids.tolist(),
           **{k: a.tolist() for k, a in zip(keys, floats6)},
           **{k: b.tolist() for k, b in zip(bkeys, bools6)},
           "filtered_torque": extra[0].tolist(), "excess_torque": extra[1].tolist(),
           "residual": residual[0].tolist(), "residual_flag": residual[1].tolist(),
           "residual_limit": residual[2].tolist()}  # fmt: skip
    assert w.tobytes() == DET_ENC(msg)


def test_bulk_decoding_reads_the_first_fields_of_a_longer_message():
    # An older schema's reader (our flags, field 2) of messages that carry more fields
    # after them, varying from message to message: the fields asked for, exactly.
    rows = np.random.default_rng(1).normal(size=(4, 2, 3))
    payloads = [
        CdrWriter().stamp(k).strings(("a", "b", "c")).array(r[0], "float64[]")
        .array(r[1], "float64[]").tobytes()
        for k, r in enumerate(rows)
    ]  # fmt: skip
    ns, (names, first) = decode_many(payloads, ["string[]", "float64[]"])
    assert ns.tolist() == [0, 1, 2, 3] and names == ["a", "b", "c"]
    np.testing.assert_array_equal(first, rows[:, 0])
    _, (_, again, second) = decode_many(payloads, ["string[]", *["float64[]"] * 2])
    np.testing.assert_array_equal(again, rows[:, 0])
    np.testing.assert_array_equal(second, rows[:, 1])


def test_qpos_is_byte_identical_and_bulk_decodes():
    rows = np.random.default_rng(0).normal(size=(5, 50))
    payloads = [CdrWriter().stamp(8_000_000 * k).array(r, "float64[]").tobytes()
                for k, r in enumerate(rows)]  # fmt: skip
    for k, (p, r) in enumerate(zip(payloads, rows)):
        assert p == Q_ENC({"header": _header(8_000_000 * k, ""), "qpos": r.tolist()})
    ns, (qpos,) = decode_many(payloads, ["float64[]"])
    assert ns.tolist() == [8_000_000 * k for k in range(5)]
    np.testing.assert_array_equal(qpos, rows)


def test_bulk_decoding_falls_back_when_the_layout_changes():
    a = CdrWriter().stamp(1).strings(("a", "b")).array(np.array([1.0, 2.0]), "float64[]")
    b = CdrWriter().stamp(2).strings(("c", "d")).array(np.array([3.0, 4.0]), "float64[]")
    ns, (_, pos) = decode_many([a.tobytes(), b.tobytes()], ["string[]", "float64[]"])
    assert ns.tolist() == [1, 2] and pos.tolist() == [[1.0, 2.0], [3.0, 4.0]]
    short = CdrWriter().stamp(3).strings(("a",)).array(np.array([1.0]), "float64[]")
    with pytest.raises(CdrError, match="different lengths"):
        decode_many([a.tobytes(), short.tobytes()], ["string[]", "float64[]"])
    with pytest.raises(CdrError, match="too short"):
        decode_fields(a.tobytes()[:-5], ["string[]", "float64[]"])
    with pytest.raises(CdrError, match="not a little-endian CDR"):
        decode_fields(b"{}", ["float64[]"])
