"""An MCAP file's records in one pass, finished or cut short: `read_raw(path) -> RawRecording`,
and `is_jointguard(path)` (cheap: only the records before the first chunk)."""

from __future__ import annotations

import struct
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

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


def read_raw(path: str | Path) -> RawRecording:
    """Every record of `path` up to its end or the point where it was cut.

    The records are framed here (opcode, length) and messages are sliced out of the
    decompressed chunks in one loop: the library's per-record objects cost about ten
    times more on a long file. Schema, channel, metadata and attachment records are
    parsed by the `mcap` library. A record that runs past the end of the file (a
    killed writer) ends the read: `complete` is False and `cut` says where. A chunk whose
    data does not decompress or parse is skipped (`damaged`), the read going on after it.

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
    try:
        _records(data, len(MAGIC), len(data), raw, {}, {}, top=True)
    except (McapError, ValueError, struct.error, EOFError, MemoryError, UnicodeError) as e:
        raw.complete = False
        raw.cut = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
    if not raw.complete and raw.cut is None:
        raw.cut = "no data-end record"
    return raw


_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log, publish time
_REC_HEAD = struct.Struct("<BQ")
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression len
_U64 = struct.Struct("<Q")
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x03, 0x04, 0x05, 0x06
_OP_FOOTER, _OP_ATTACHMENT, _OP_METADATA, _OP_DATA_END = 0x02, 0x09, 0x0C, 0x0F


def _records(
    buf: bytes, off: int, end: int, raw: RawRecording, schemas: dict, channels: dict, top: bool
) -> None:
    from io import BytesIO

    from mcap.data_stream import ReadDataStream
    from mcap.records import Attachment, Channel, Metadata, Schema

    messages = raw.messages
    topic_of = {cid: ch.topic for cid, ch in channels.items()}
    where = "file" if top else "chunk"
    while off < end:
        if off + 9 > end:
            raise ValueError(f"cut inside a record header at byte {off} of the {where}")
        op, length = _REC_HEAD.unpack_from(buf, off)
        body, nxt = off + 9, off + 9 + length
        if nxt > end:
            raise ValueError(f"record 0x{op:02x} at byte {off} runs past the end of the {where}")
        if op == _OP_MESSAGE:
            _, _, cid, _, log_time, _ = _MSG_HEAD.unpack_from(buf, off)
            topic = topic_of.get(cid)
            if topic is not None:
                messages[topic].append((log_time, buf[body + 22 : nxt]))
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
            if op == _OP_SCHEMA:
                sch = Schema.read(sub)
                schemas[sch.id] = sch
            elif op == _OP_CHANNEL:
                ch = Channel.read(sub)
                channels[ch.id] = ch
                topic_of[ch.id] = ch.topic
                raw.encodings[ch.topic] = ch.message_encoding
                known = schemas.get(ch.schema_id)
                raw.schema_names[ch.topic] = known.name if known is not None else ""
            elif op == _OP_METADATA:
                md = Metadata.read(sub)
                raw.metadata[md.name] = dict(md.metadata)
            else:
                att = Attachment.read(sub)
                raw.attachments[att.name] = bytes(att.data)
        elif op == _OP_DATA_END and top:
            raw.complete = True
        elif op == _OP_FOOTER and top:
            return
        off = nxt


def _chunk_data(buf: bytes, body: int, nxt: int, off: int) -> bytes:
    """The decompressed records of the chunk record whose content is `buf[body:nxt]`."""
    _, _, usize, _, clen = _CHUNK_HEAD.unpack_from(buf, body)
    p = body + _CHUNK_HEAD.size
    compression = bytes(buf[p : p + clen]).decode()
    p += clen
    (rlen,) = _U64.unpack_from(buf, p)
    p += 8
    if p + rlen > nxt:
        raise ValueError(f"chunk at byte {off}: its records run past the record")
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
        raise ValueError(f"chunk at byte {off} does not decompress ({e})") from None
    raise ValueError(f"chunk at byte {off}: unknown compression {compression!r}")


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
