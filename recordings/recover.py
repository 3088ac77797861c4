"""`recover(path, out)`: rewrite an unfinished recording (a killed writer) as a finished,
indexed MCAP file with everything that reached the disk.

The input is streamed up to the cut (the mcap library raises `McapError`, or
`struct.error` inside a half-written record: both end the read); schemas,
channels, metadata, attachments and messages are written again in their
order, and the new file gets its summary and index. The input is never changed.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

from .errors import RecordingError

__all__ = ["RecoverResult", "default_output", "recover"]

_MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class RecoverResult:
    """What a recovery wrote: `messages` per topic, the log-time range (ns) and why the
    input's read stopped (`cut`, None when the input was already complete)."""

    path: Path
    messages: dict[str, int]
    t_start_ns: int | None
    t_end_ns: int | None
    cut: str | None

    @property
    def total(self) -> int:
        return sum(self.messages.values())


def default_output(path: str | Path) -> Path:
    """`DIR/NAME.recovered.mcap` beside `path`."""
    p = Path(path)
    return p.with_name(p.stem + ".recovered.mcap")


def recover(
    path: str | Path, out: str | Path | None = None, overwrite: bool = False
) -> RecoverResult:
    """Copy what is readable of `path` into a finished MCAP file `out` (default:
    `default_output(path)`). Raises `RecordingError` naming the file and the problem."""
    from mcap.exceptions import McapError
    from mcap.records import Attachment, Channel, DataEnd, Footer, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import CompressionType, Writer

    src = Path(path)
    dst = Path(out) if out is not None else default_output(src)
    try:
        size = src.stat().st_size
    except OSError as e:
        raise RecordingError(src, f"cannot open: {e.strerror or e}") from None
    if size == 0:
        raise RecordingError(src, "empty file (0 bytes): nothing to recover")
    if dst.resolve() == src.resolve():
        raise RecordingError(src, "the output must be another file than the input")
    if dst.exists() and not overwrite:
        raise RecordingError(dst, "exists already (choose another output)")
    counts: dict[str, int] = {}
    t0 = t1 = None
    cut: str | None = "no data-end record"
    tmp = dst.with_name(dst.name + ".part")
    with src.open("rb") as f:
        if f.read(len(_MAGIC)) != _MAGIC:
            raise RecordingError(src, "not an MCAP file: nothing to recover")
        f.seek(0)
        with tmp.open("wb") as g:
            w: Writer | None = None
            schema_ids: dict[int, int] = {0: 0}
            channels: dict[int, tuple[int, str]] = {}
            try:
                for rec in StreamReader(f, record_size_limit=size).records:
                    if isinstance(rec, Header):
                        w = Writer(g, compression=CompressionType.ZSTD)
                        w.start(profile=rec.profile, library=rec.library)
                        continue
                    if w is None:
                        raise RecordingError(src, "no MCAP header record")
                    if isinstance(rec, Schema) and rec.id not in schema_ids:
                        schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                    elif isinstance(rec, Channel) and rec.id not in channels:
                        cid = w.register_channel(
                            rec.topic,
                            rec.message_encoding,
                            schema_ids.get(rec.schema_id, 0),
                            dict(rec.metadata),
                        )
                        channels[rec.id] = (cid, rec.topic)
                    elif isinstance(rec, Message) and rec.channel_id in channels:
                        cid, topic = channels[rec.channel_id]
                        w.add_message(cid, rec.log_time, rec.data, rec.publish_time, rec.sequence)
                        counts[topic] = counts.get(topic, 0) + 1
                        t0 = rec.log_time if t0 is None else min(t0, rec.log_time)
                        t1 = rec.log_time if t1 is None else max(t1, rec.log_time)
                    elif isinstance(rec, Metadata):
                        w.add_metadata(rec.name, dict(rec.metadata))
                    elif isinstance(rec, Attachment):
                        w.add_attachment(
                            rec.log_time, rec.create_time, rec.name, rec.media_type, rec.data
                        )
                    elif isinstance(rec, DataEnd):
                        cut = None
                    elif isinstance(rec, Footer):
                        break
            except (McapError, struct.error, EOFError, ValueError) as e:
                if isinstance(e, RecordingError):
                    raise
                cut = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
            if w is None:
                tmp.unlink(missing_ok=True)
                raise RecordingError(src, "cut before its header: nothing to recover")
            w.add_metadata("recovery", {"from": src.name, "cut": cut or ""})
            w.finish()
    tmp.replace(dst)
    return RecoverResult(dst, counts, t0, t1, cut)
