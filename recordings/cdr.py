"""ROS 2 CDR (little-endian, XCDR1 plain) for the messages of `recordings.schemas`, with numpy.

The output is byte-identical to `mcap_ros2`'s encoder (tested) and about 7x
faster. Alignment is relative to the end of the 4-byte encapsulation header;
an empty array of 8-byte numbers gets no alignment padding (as in mcap_ros2).

Decoding has a bulk path: every message our writer puts on a topic has the same
layout (same joints, same names), so a whole topic is decoded with one numpy
view per field; a topic whose messages differ falls back to one parse each.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["CdrError", "CdrWriter", "FieldKind", "decode_fields", "decode_many", "stamp_of"]

_HEADER = b"\x00\x01\x00\x00"  # CDR_LE, options 0
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")

#: Field kinds after the header: scalars "bool"; arrays "string[]", "int32[]", "float64[]",
#: "bool[]".
FieldKind = str
_DTYPES: dict[str, np.dtype[Any]] = {
    "float64[]": np.dtype("<f8"),
    "int32[]": np.dtype("<i4"),
    "bool[]": np.dtype("u1"),
}


class CdrError(ValueError):
    """A payload that does not decode as the expected message."""


class CdrWriter:
    """Builds one CDR message: `stamp(ns, frame_id)` first, then fields in definition order."""

    __slots__ = ("_off", "_parts")

    def __init__(self) -> None:
        self._parts: list[bytes] = [_HEADER]
        self._off = 0

    def _pad(self, size: int) -> None:
        pad = -self._off % size
        if pad:
            self._parts.append(b"\x00" * pad)
            self._off += pad

    def _raw(self, b: bytes) -> None:
        self._parts.append(b)
        self._off += len(b)

    def stamp(self, t_ns: int, frame_id: str = "") -> CdrWriter:
        """std_msgs/Header: sec, nanosec of `t_ns` (integer ns), then `frame_id`."""
        sec, nsec = divmod(int(t_ns), 1_000_000_000)
        self._pad(4)
        self._raw(_STAMP.pack(sec, nsec))
        return self.string(frame_id)

    def string(self, s: str) -> CdrWriter:
        data = s.encode()
        self._pad(4)
        self._raw(_U32.pack(len(data) + 1) + data + b"\x00")
        return self

    def strings(self, values: Sequence[str]) -> CdrWriter:
        """string[]; a tuple's encoding is cached (joint names repeat in every message)."""
        if isinstance(values, tuple):
            self._raw(_strings_block(values, self._off % 8))
            return self
        self._pad(4)
        self._raw(_U32.pack(len(values)))
        for s in values:
            self.string(s)
        return self

    def boolean(self, value: bool) -> CdrWriter:
        self._raw(b"\x01" if value else b"\x00")
        return self

    def array(self, values: np.ndarray, kind: FieldKind) -> CdrWriter:
        """A sequence: uint32 count, then the elements (aligned to their size when any)."""
        dt = _DTYPES[kind]
        a = np.ascontiguousarray(values, dtype=dt)
        self._pad(4)
        self._raw(_U32.pack(a.size))
        if a.size:
            self._pad(dt.itemsize)
            self._raw(a.tobytes())
        return self

    def tobytes(self) -> bytes:
        return b"".join(self._parts)


@functools.lru_cache(maxsize=64)
def _strings_block(values: tuple[str, ...], phase: int) -> bytes:
    """The bytes `CdrWriter.strings` adds at an offset `phase` (mod 8), padding included."""
    w = CdrWriter()
    w._off = phase
    w.strings(list(values))
    return b"".join(w._parts[1:])


class _Reader:
    __slots__ = ("buf", "off")

    def __init__(self, buf: bytes) -> None:
        if len(buf) < 4 or buf[:2] != b"\x00\x01":
            raise CdrError("not a little-endian CDR payload")
        self.buf = memoryview(buf)[4:]
        self.off = 0

    def _pad(self, size: int) -> None:
        self.off += -self.off % size

    def _need(self, n: int) -> None:
        if self.off + n > len(self.buf):
            raise CdrError(f"payload too short ({len(self.buf) + 4} bytes)")

    def u32(self) -> int:
        self._pad(4)
        self._need(4)
        (v,) = _U32.unpack_from(self.buf, self.off)
        self.off += 4
        return v

    def stamp(self) -> int:
        self._pad(4)
        self._need(8)
        sec, nsec = _STAMP.unpack_from(self.buf, self.off)
        self.off += 8
        self.string()
        return sec * 1_000_000_000 + nsec

    def string(self) -> str:
        n = self.u32()
        if n == 0:  # tolerated: some writers send an empty string as length 0
            return ""
        self._need(n)
        s = bytes(self.buf[self.off : self.off + n - 1]).decode("utf-8", "replace")
        self.off += n
        return s

    def boolean(self) -> bool:
        self._need(1)
        v = self.buf[self.off] != 0
        self.off += 1
        return v

    def array(self, kind: FieldKind) -> tuple[int, int]:
        """(offset, count) of a numeric sequence; the reader moves past it."""
        n = self.u32()
        if kind == "string[]":
            for _ in range(n):
                self.string()
            return self.off, n
        dt = _DTYPES[kind]
        if n:
            self._pad(dt.itemsize)
        start = self.off
        self._need(n * dt.itemsize)
        self.off += n * dt.itemsize
        return start, n


def stamp_of(payload: bytes) -> int:
    """The header stamp (integer ns) of a message that starts with std_msgs/Header."""
    return _Reader(payload).stamp()


def decode_fields(payload: bytes, kinds: Sequence[FieldKind]) -> list[object]:
    """One message: `[stamp_ns, field...]`; arrays as numpy (bool[] as bool), string[] as list."""
    r = _Reader(payload)
    out: list[object] = [r.stamp()]
    for kind in kinds:
        if kind == "bool":
            out.append(r.boolean())
        elif kind == "string[]":
            n = r.u32()
            out.append([r.string() for _ in range(n)])
        else:
            start, n = r.array(kind)
            dt = _DTYPES[kind]
            a = np.frombuffer(r.buf, dtype=dt, count=n, offset=start)
            out.append(a.astype(bool) if kind == "bool[]" else a.copy())
    return out


@dataclass(frozen=True)
class _Layout:
    size: int
    fields: list[tuple[int, int]]  # (offset in the body after the 4-byte header, count)
    end: int  # offset in the body after the last field read


def _layout(payload: bytes, kinds: Sequence[FieldKind]) -> _Layout:
    r = _Reader(payload)
    r.stamp()
    fields = []
    for kind in kinds:
        if kind == "bool":
            fields.append((r.off, 1))
            r.boolean()
        else:
            fields.append(r.array(kind))
    return _Layout(len(payload), fields, r.off)


def decode_many(
    payloads: Sequence[bytes], kinds: Sequence[FieldKind]
) -> tuple[np.ndarray, list[object]]:
    """A whole topic: `(stamps_ns (T,), [field...])`, numeric fields stacked to `(T, n)`
    (scalars `(T,)`), `string[]` fields as the first message's list. `kinds` may be the
    first fields of the messages only (those of an older schema): the rest is not read.

    Raises `CdrError` when a message does not decode or the arrays' lengths differ
    between messages.
    """
    if not payloads:
        return np.zeros(0, dtype=np.int64), [None] * len(kinds)
    lay = _layout(payloads[0], kinds)
    if all(len(p) == lay.size for p in payloads):
        joined = b"".join(payloads)
        rows = np.frombuffer(joined, dtype=np.uint8).reshape(len(payloads), lay.size)
        body = rows[:, 4:]

        def column(off: int, n: int, dt: np.dtype) -> np.ndarray:
            # A strided view of the field in every row, copied once into native order.
            view = np.ndarray((len(payloads), n), dt, joined, 4 + off, (lay.size, dt.itemsize))
            return np.array(view, dtype=dt.newbyteorder("="))

        # Identical layouts need identical constant parts (names, counts): everything but
        # the stamp and the numbers must equal the first message's bytes.
        const = np.ones(lay.size - 4, dtype=bool)
        const[:8] = False
        const[lay.end :] = False  # fields after the ones asked for (a newer schema's) vary
        for (off, n), kind in zip(lay.fields, kinds):
            if kind == "bool":
                const[off] = False
            elif kind != "string[]":
                const[off : off + n * _DTYPES[kind].itemsize] = False
        # Compared span by span (contiguous slices): a boolean mask would copy them all.
        edges = np.flatnonzero(np.diff(np.concatenate(([0], const.view(np.int8), [0]))))
        for a, b in zip(edges[::2], edges[1::2]):
            if not (body[:, a:b] == body[0, a:b]).all():
                return _decode_each(payloads, kinds)
        first = decode_fields(payloads[0], kinds)
        stamps = column(0, 2, np.dtype("<i4")).astype(np.int64)
        ns = stamps[:, 0] * 1_000_000_000 + stamps[:, 1]
        out: list[object] = []
        for (off, n), kind, val in zip(lay.fields, kinds, first[1:]):
            if kind == "string[]":
                out.append(val)
            elif kind == "bool":
                out.append(body[:, off] != 0)
            else:
                block = column(off, n, _DTYPES[kind])
                out.append(block != 0 if kind == "bool[]" else block)
        return ns, out
    return _decode_each(payloads, kinds)


def _decode_each(
    payloads: Sequence[bytes], kinds: Sequence[FieldKind]
) -> tuple[np.ndarray, list[object]]:
    rows = [decode_fields(p, kinds) for p in payloads]
    ns = np.array([r[0] for r in rows], dtype=np.int64)
    out: list[object] = []
    for i, kind in enumerate(kinds, start=1):
        col = [r[i] for r in rows]
        if kind == "string[]":
            out.append(col[0])
            continue
        lengths = {np.asarray(c).size for c in col}
        if len(lengths) != 1:
            raise CdrError(f"field {i} has different lengths across messages: {sorted(lengths)}")
        out.append(np.asarray(col))
    return ns, out
