"""Read MCAP recordings, including truncated ones (a killed recorder leaves no summary or footer).

`records(path)` walks the file's top-level records by hand, so it knows where the last
complete one ends; `read_messages(path)` yields (topic, log_time_ns, payload) in file order,
stopping cleanly at the first incomplete record; `summarize(path)` gives topics, counts,
duration and, for a cut-short file, where and how it ends (`groundstation recover` then
writes a complete, indexed copy: `recording.recover`).
"""
from __future__ import annotations

import io
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Iterator

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import breakup_chunk

from groundstation.core.errors import UserError

MAGIC = b"\x89MCAP0\r\n"
RECORD_LIMIT = 1 << 31  # a record longer than this is corruption, not data


@dataclass
class RecordingSummary:
    path: str
    counts: dict[str, int] = field(default_factory=dict)
    schemas: dict[str, str] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None
    truncated: bool = False  # no footer: the recorder never finished the file
    problem: str = ""  # how the file ends, when truncated
    size: int = 0  # bytes in the file
    good_bytes: int = 0  # bytes up to the end of the last complete record
    bad_chunks: int = 0  # complete chunks whose data does not decompress or match its CRC (skipped)
    lost_span: tuple[int, int] | None = None  # log times of the incomplete last chunk, if its header survived

    @property
    def messages(self) -> int:
        return sum(self.counts.values())

    @property
    def duration(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9


class Truncated(Exception):
    """The file ends (or turns to garbage) at byte `offset`, inside what `what` names."""

    def __init__(self, offset: int, what: str, span: tuple[int, int] | None = None) -> None:
        super().__init__(f"the file ends at byte {offset} inside {what}")
        self.offset, self.what, self.span = offset, what, span


def _open(path: str | Path) -> BinaryIO:
    p = Path(path)
    try:
        return open(p, "rb")
    except OSError as exc:
        raise UserError(f"{p}: cannot open recording: {exc.strerror or exc}") from None


def records(f: BinaryIO, where: str = "recording") -> Iterator[tuple[int, int, bytes]]:
    """(offset, opcode, content) of every complete top-level record up to the footer; raises
    `Truncated` where the file stops short, UserError when it is no MCAP file at all."""
    if f.read(8) != MAGIC:
        raise UserError(f"{where}: not an MCAP file")
    off = 8
    while True:
        head = f.read(9)
        if len(head) < 9:
            raise Truncated(off, "a record header" if head else "the data section (no summary, no footer)")
        op, n = struct.unpack("<BQ", head)
        if n > RECORD_LIMIT or op == 0:
            raise Truncated(off, f"garbage (opcode {op:#x}, length {n})")
        body = f.read(n)
        if len(body) < n:
            span = struct.unpack_from("<QQ", body) if op == Opcode.CHUNK and len(body) >= 16 else None
            raise Truncated(off, f"a {'chunk' if op == Opcode.CHUNK else f'record (opcode {op:#x})'} "
                                 f"({len(body)} of {n} bytes written)", span)
        yield off, op, body
        off += 9 + n
        if op == Opcode.FOOTER:
            if f.read(8) != MAGIC:
                raise Truncated(off, "the closing magic")
            return


def _stream(body: bytes) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(body))


def scan(path: str | Path, summary: RecordingSummary | None = None,
         on_schema=None, on_channel=None) -> Iterator[Message]:
    """Every complete message (chunked or not) in file order; `summary` (if given) learns how the
    file ends. Chunks that fail to decompress or whose CRC does not match are skipped and counted."""
    s = summary if summary is not None else RecordingSummary(path=str(path))
    with _open(path) as f:
        f.seek(0, io.SEEK_END)
        s.size = f.tell()
        f.seek(0)
        try:
            for off, op, body in records(f, str(path)):
                s.good_bytes = off + 9 + len(body)
                if op == Opcode.CHUNK:
                    try:
                        inner = breakup_chunk(Chunk.read(_stream(body)), validate_crc=True)
                    except Exception:  # bad zstd data, CRC mismatch, malformed records: the chunk is lost
                        s.bad_chunks += 1
                        continue
                elif op in (Opcode.MESSAGE, Opcode.SCHEMA, Opcode.CHANNEL):
                    r = _stream(body)
                    inner = [Message.read(r, len(body)) if op == Opcode.MESSAGE else
                             Schema.read(r) if op == Opcode.SCHEMA else Channel.read(r)]
                else:
                    continue
                for rec in inner:
                    if isinstance(rec, Message):
                        yield rec
                    elif isinstance(rec, Schema):
                        if on_schema is not None:
                            on_schema(rec)
                    elif isinstance(rec, Channel) and on_channel is not None:
                        on_channel(rec)
        except Truncated as exc:
            s.truncated = True
            s.problem = str(exc)
            s.lost_span = exc.span


def read_messages(path: str | Path, topics: set[str] | None = None) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log_time_ns, payload) of every complete message, in file order."""
    channels: dict[int, str] = {}
    for m in scan(path, on_channel=lambda c: channels.__setitem__(c.id, c.topic)):
        topic = channels.get(m.channel_id, f"#{m.channel_id}")
        if topics is None or topic in topics:
            yield topic, m.log_time, m.data


def summarize(path: str | Path) -> RecordingSummary:
    s = RecordingSummary(path=str(path))
    channels: dict[int, str] = {}
    schema_names: dict[int, str] = {}

    def channel(c: Channel) -> None:
        channels[c.id] = c.topic
        s.schemas[c.topic] = schema_names.get(c.schema_id, "")

    for m in scan(path, s, on_schema=lambda x: schema_names.__setitem__(x.id, x.name), on_channel=channel):
        topic = channels.get(m.channel_id, f"#{m.channel_id}")
        s.counts[topic] = s.counts.get(topic, 0) + 1
        t = m.log_time
        s.start_ns = t if s.start_ns is None else min(s.start_ns, t)
        s.end_ns = t if s.end_ns is None else max(s.end_ns, t)
    return s
