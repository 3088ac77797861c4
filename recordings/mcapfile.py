"""An MCAP file's records in one pass, finished or cut short: `read_raw(path) -> RawRecording`,
and `is_jointguard(path)` (cheap: only the records before the first chunk)."""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import NoReturn

from . import schemas as S
from .errors import RecordingError

__all__ = ["MAGIC", "RawRecording", "is_jointguard", "read_raw"]

MAGIC = b"\x89MCAP0\r\n"  # the first and last 8 bytes of every MCAP file


@dataclass
class RawRecording:
    """The records of an MCAP file by kind: `messages[topic]` is a list of
    `(log_time_ns, payload)`; `encodings[topic]` the channel's message encoding."""

    path: Path
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=lambda: defaultdict(list))
    encodings: dict[str, str] = field(default_factory=dict)
    schema_names: dict[str, str] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    complete: bool = False
    cut: str | None = None  # why reading stopped early
    # Chunks whose data could not be read (their messages are lost; reading went on after
    # them), and whether the file ends as a finished one does (damage, not a killed writer).
    damaged: list[str] = field(default_factory=list)
    finished: bool = False
    # Messages of a channel never defined (its record was in damaged bytes): dropped.
    orphans: int = 0


def read_raw(path: str | Path) -> RawRecording:
    """Every record of `path` up to its end or the point where it was cut.

    The records are framed here (opcode, length) and messages are sliced out of the
    decompressed chunks in one loop: the library's per-record objects cost about ten
    times more on a long file. Schema, channel, metadata and attachment records are
    parsed by the `mcap` library. A chunk whose data does not decompress or parse is
    skipped (`damaged`), the read going on after it. Where the framing itself breaks (a
    record that runs past the end of the file or does not parse), the read goes on from
    the next intact chunk (`_resync`: the summary's chunk index of a finished file, else
    a scan for a chunk whose frame, size and CRC agree), noting the bytes skipped in
    `damaged`; with none after it the read ends there (a killed writer): `complete` is
    False and `cut` says where.

    Raises `RecordingError` for a missing, empty or non-MCAP file.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError as e:
        raise RecordingError(path, f"cannot open: {e.strerror or e}") from None
    if size == 0:
        raise RecordingError(path, "empty file (0 bytes), not an MCAP recording")
    with path.open("rb") as f:
        head = f.read(len(MAGIC))
        if head != MAGIC:
            raise RecordingError(path, f"not an MCAP file (it starts with {head[:8]!r})")
        f.seek(0)
        data = f.read()
    from mcap.exceptions import McapError

    raw = RawRecording(path)
    raw.finished = len(data) >= 2 * len(MAGIC) and data.endswith(MAGIC)
    schemas: dict = {}
    channels: dict = {}
    off = len(MAGIC)
    while True:
        try:
            _records(data, off, len(data), raw, schemas, channels, top=True)
            break
        except _Broken as e:
            nxt = _resync(data, e.offset, raw, schemas, channels)
            if nxt is None:
                if raw.complete:  # past the data-end record: only the summary's index is lost
                    raw.damaged.append(f"summary from byte {e.offset}: {e.cause}")
                else:
                    raw.cut = e.cause
                break
            raw.damaged.append(f"bytes {e.offset}-{nxt}: {e.cause}; read on from the chunk there")
            off = nxt
        except (McapError, ValueError, struct.error, EOFError, MemoryError, UnicodeError) as e:
            raw.complete = False
            raw.cut = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
            break
    if not raw.complete and raw.cut is None:
        raw.cut = "no data-end record"
    return raw


_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log, publish time
_REC_HEAD = struct.Struct("<BQ")
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression len
_U64 = struct.Struct("<Q")
_U16 = struct.Struct("<H")
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x03, 0x04, 0x05, 0x06
_OP_CHUNK_INDEX = 0x08
_OP_FOOTER, _OP_ATTACHMENT, _OP_METADATA, _OP_DATA_END = 0x02, 0x09, 0x0C, 0x0F


def _records(
    buf: bytes, off: int, end: int, raw: RawRecording, schemas: dict, channels: dict, top: bool
) -> None:
    from io import BytesIO

    from mcap.data_stream import ReadDataStream
    from mcap.exceptions import McapError
    from mcap.records import Attachment, Metadata

    messages = raw.messages
    topic_of = {cid: ch.topic for cid, ch in channels.items()}
    where = "file" if top else "chunk"
    while off < end:
        if off + 9 > end:
            _fail(top, off, f"cut inside a record header at byte {off} of the {where}")
        op, length = _REC_HEAD.unpack_from(buf, off)
        body, nxt = off + 9, off + 9 + length
        if nxt > end:
            _fail(top, off, f"record 0x{op:02x} at byte {off} runs past the end of the {where}")
        if op == _OP_MESSAGE:
            _, _, cid, _, log_time, _ = _MSG_HEAD.unpack_from(buf, off)
            topic = topic_of.get(cid)
            if topic is not None:
                messages[topic].append((log_time, buf[body + 22 : nxt]))
            else:
                raw.orphans += 1
        elif op == _OP_CHUNK and top:
            try:
                inner = _chunk_data(buf, body, nxt, off)
                _records(inner, 0, len(inner), raw, schemas, channels, False)
            except (ValueError, struct.error, EOFError, UnicodeError) as e:
                # Its frame is whole (its length led here): the next record is intact.
                raw.damaged.append(f"chunk at byte {off}: {e}")
            topic_of = {cid: ch.topic for cid, ch in channels.items()}
        elif op in (_OP_SCHEMA, _OP_CHANNEL, _OP_METADATA, _OP_ATTACHMENT):
            sub = ReadDataStream(BytesIO(buf[body:nxt]))
            try:
                if op in (_OP_SCHEMA, _OP_CHANNEL):
                    _definition(op, buf[body:nxt], raw, schemas, channels)
                    topic_of = {cid: ch.topic for cid, ch in channels.items()}
                elif op == _OP_METADATA:
                    md = Metadata.read(sub)
                    raw.metadata[md.name] = dict(md.metadata)
                else:
                    att = Attachment.read(sub)
                    raw.attachments[att.name] = bytes(att.data)
            except (McapError, ValueError, struct.error, EOFError, MemoryError, UnicodeError) as e:
                _fail(top, off, f"record 0x{op:02x} at byte {off} does not parse ({e})", e)
        elif op == _OP_DATA_END and top:
            raw.complete = True
        elif op == _OP_FOOTER and top:
            return
        off = nxt


class _Broken(Exception):
    """The file's framing breaks at byte `offset`: `cause` says how."""

    def __init__(self, offset: int, cause: str) -> None:
        super().__init__(cause)
        self.offset, self.cause = offset, cause


def _fail(top: bool, off: int, cause: str, error: Exception | None = None) -> NoReturn:
    """A record at `off` that cannot be framed or parsed: in the file, a break the read
    resumes after (`_Broken`); inside a chunk, that chunk's damage (ValueError)."""
    if top:
        raise _Broken(off, cause)
    raise ValueError(cause) from error


def _definition(op: int, body: bytes, raw: RawRecording, schemas: dict, channels: dict) -> None:
    """A schema or channel record's content, kept (a channel: its topic's encoding and
    schema name)."""
    from io import BytesIO

    from mcap.data_stream import ReadDataStream
    from mcap.records import Channel, Schema

    sub = ReadDataStream(BytesIO(body))
    if op == _OP_SCHEMA:
        sch = Schema.read(sub)
        schemas[sch.id] = sch
        return
    ch = Channel.read(sub)
    channels[ch.id] = ch
    raw.encodings[ch.topic] = ch.message_encoding
    known = schemas.get(ch.schema_id)
    raw.schema_names[ch.topic] = known.name if known is not None else ""


def _resync(
    buf: bytes, broken: int, raw: RawRecording, schemas: dict, channels: dict
) -> int | None:
    """The offset of the first intact chunk record after byte `broken`, or None.

    A finished file's summary lists every chunk's offset and repeats the schemas and
    channels (those defined in the damaged bytes are taken from there); otherwise, or
    where the summary is damaged too, the bytes after `broken` are searched for a chunk
    record whose frame, record length, decompressed size and CRC all agree."""
    for at in _summary_chunks(buf, raw, schemas, channels):
        if at > broken and _whole_chunk(buf, at):
            return at
    at = buf.find(bytes([_OP_CHUNK]), broken + 1)
    while at != -1:
        if _whole_chunk(buf, at):
            return at
        at = buf.find(bytes([_OP_CHUNK]), at + 1)
    return None


_FOOTER = struct.Struct("<BQQQI")  # opcode, length, summary start, summary offsets, crc


def _summary_chunks(buf: bytes, raw: RawRecording, schemas: dict, channels: dict) -> list[int]:
    """The chunk offsets of a finished file's summary (its schemas and channels kept where
    not known yet); [] without a readable summary."""
    foot = len(buf) - len(MAGIC) - _FOOTER.size
    if not raw.finished or foot < len(MAGIC):
        return []
    op, length, start, _, _ = _FOOTER.unpack_from(buf, foot)
    if op != _OP_FOOTER or length != _FOOTER.size - 9 or not len(MAGIC) <= start < foot:
        return []
    found, off = [], start
    while off + 9 <= foot:
        op, length = _REC_HEAD.unpack_from(buf, off)
        body, nxt = off + 9, off + 9 + length
        if nxt > foot:
            break
        try:
            if op == _OP_CHUNK_INDEX:
                found.append(_U64.unpack_from(buf, body + 16)[0])  # after the start, end times
            elif op == _OP_SCHEMA and _U16.unpack_from(buf, body)[0] not in schemas:
                _definition(op, buf[body:nxt], raw, schemas, channels)
            elif op == _OP_CHANNEL and _U16.unpack_from(buf, body)[0] not in channels:
                _definition(op, buf[body:nxt], raw, schemas, channels)
        except (ValueError, struct.error, EOFError, UnicodeError):
            break
        off = nxt
    return sorted(found)


def _whole_chunk(buf: bytes, at: int) -> bool:
    """A chunk record starts at `at`: its frame fits the file, its records' length fills
    it exactly, and its data decompresses to the stated size with the stated CRC (when
    the writer stored one)."""
    if at + 9 + _CHUNK_HEAD.size + 8 > len(buf):
        return False
    op, length = _REC_HEAD.unpack_from(buf, at)
    body, nxt = at + 9, at + 9 + length
    if op != _OP_CHUNK or nxt > len(buf):
        return False
    t0, t1, usize, crc, clen = _CHUNK_HEAD.unpack_from(buf, body)
    p = body + _CHUNK_HEAD.size + clen
    if t0 > t1 or clen > 16 or p + 8 > nxt or p + 8 + _U64.unpack_from(buf, p)[0] != nxt:
        return False
    try:
        inner = _chunk_data(buf, body, nxt, at)
    except (ValueError, struct.error, UnicodeError):
        return False
    return len(inner) == usize and (crc == 0 or zlib.crc32(inner) == crc)


def _chunk_data(buf: bytes, body: int, nxt: int, off: int) -> bytes:
    """The decompressed records of the chunk record whose content is `buf[body:nxt]`."""
    _, _, usize, _, clen = _CHUNK_HEAD.unpack_from(buf, body)
    p = body + _CHUNK_HEAD.size
    compression = bytes(buf[p : p + clen]).decode()
    p += clen
    (rlen,) = _U64.unpack_from(buf, p)
    p += 8
    if p + rlen > nxt:
        raise ValueError("its records run past the record")
    data = buf[p : p + rlen]
    try:
        if compression == "zstd":
            import zstandard

            return zstandard.ZstdDecompressor().decompress(data, max_output_size=usize)
        if compression == "lz4":
            import lz4.frame

            return lz4.frame.decompress(data)
        if compression == "":
            return bytes(data)
    except Exception as e:  # zstd/lz4 errors are not ValueErrors
        raise ValueError(f"it does not decompress ({e})") from None
    raise ValueError(f"unknown compression {compression!r}")


def is_jointguard(path: str | Path) -> bool:
    """True when `path` is an MCAP file our writer made: its `session` metadata (written
    before the first chunk) names a jointguard format. Reads only the file's first records."""
    from mcap.exceptions import McapError
    from mcap.records import Chunk, Message, Metadata
    from mcap.stream_reader import StreamReader

    try:
        with Path(path).open("rb") as f:
            if f.read(len(MAGIC)) != MAGIC:
                return False
            f.seek(0)
            for rec in StreamReader(f, emit_chunks=True).records:
                if isinstance(rec, Metadata) and rec.name == S.METADATA_SESSION:
                    return "format_version" in rec.metadata
                if isinstance(rec, Chunk | Message):
                    return False
    except (OSError, McapError, struct.error, EOFError, ValueError):
        return False
    return False
