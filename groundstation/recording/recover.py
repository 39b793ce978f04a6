"""Make a truncated recording (a killed station's: no summary, no footer) whole again.

`recover(src, out)` copies every complete message of `src` (in file order, with its schemas
and channels) into `out` through the `mcap` package's own Writer: chunked, zstd, chunk and
message indexes, statistics, summary and CRCs, so indexed readers (Foxglove, `@mcap/core`,
the `mcap` SeekingReader) open it. What could not be kept is reported: the incomplete tail
(bytes, and the time span of the chunk being written when its header survived) and any
complete chunk whose data is damaged.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mcap.records import Channel, Schema
from mcap.writer import CompressionType, Writer

from groundstation.core.errors import UserError
from groundstation.recording.reader import RecordingSummary, scan


@dataclass
class RecoverReport:
    source: RecordingSummary
    out: Path
    messages: int
    start_ns: int | None
    end_ns: int | None
    topics: int

    def lines(self) -> list[str]:
        s = self.source
        span = f"{(self.end_ns - self.start_ns) / 1e9:.2f} s" if self.start_ns is not None and self.end_ns is not None else "0 s"
        out = [f"wrote {self.out}: {self.messages} messages on {self.topics} topics over {span}, indexed"]
        if not s.truncated:
            out.append(f"{s.path} was already complete: nothing lost")
            return out
        lost = s.size - s.good_bytes
        tail = f"lost the last {lost} bytes ({s.problem})"
        if s.lost_span is not None and self.end_ns is not None:
            t0, t1 = s.lost_span
            tail += f": the chunk being written, messages up to {(t1 - self.end_ns) / 1e9:.2f} s after the last kept one"
        out.append(tail)
        if s.bad_chunks:
            out.append(f"skipped {s.bad_chunks} damaged chunk(s) (CRC or compression errors)")
        return out


def recover(src: str | Path, out: str | Path) -> RecoverReport:
    src, out = Path(src), Path(out)
    if not src.is_file():
        raise UserError(f"{src}: no such recording")
    if out.exists():
        raise UserError(f"{out}: already exists (name a new file)")
    summary = RecordingSummary(path=str(src))
    schemas: dict[int, int] = {0: 0}  # source id -> output id
    channels: dict[int, int] = {}
    pending: dict[int, Channel] = {}  # channels seen before their schema (never in our files, allowed by the spec)
    count, t_first, t_last = 0, None, None
    used: set[int] = set()
    try:
        f = open(out, "xb")
    except OSError as exc:
        raise UserError(f"{out}: cannot write ({exc.strerror or exc})") from None
    with f:
        w = Writer(f, chunk_size=1 << 20, compression=CompressionType.ZSTD, enable_data_crcs=True)
        w.start(profile="", library="groundstation recover")

        def on_schema(s: Schema) -> None:
            if s.id not in schemas:
                schemas[s.id] = w.register_schema(name=s.name, encoding=s.encoding, data=s.data)

        def on_channel(c: Channel) -> None:
            if c.id in channels:
                return
            if c.schema_id not in schemas:
                pending[c.id] = c
                return
            channels[c.id] = w.register_channel(topic=c.topic, message_encoding=c.message_encoding,
                                                schema_id=schemas[c.schema_id], metadata=dict(c.metadata))

        for m in scan(src, summary, on_schema=on_schema, on_channel=on_channel):
            if m.channel_id not in channels:
                c = pending.pop(m.channel_id, None)
                if c is None:
                    continue  # a message of a channel never declared: nothing a reader could decode
                channels[c.id] = w.register_channel(topic=c.topic, message_encoding=c.message_encoding,
                                                    schema_id=schemas.get(c.schema_id, 0), metadata=dict(c.metadata))
            w.add_message(channel_id=channels[m.channel_id], log_time=m.log_time, data=m.data,
                          publish_time=m.publish_time, sequence=m.sequence)
            count += 1
            used.add(m.channel_id)
            t_first = m.log_time if t_first is None else min(t_first, m.log_time)
            t_last = m.log_time if t_last is None else max(t_last, m.log_time)
        w.finish()
    return RecoverReport(summary, out, count, t_first, t_last, len(used))
