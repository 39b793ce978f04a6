"""Read MCAP recordings, including truncated ones (a killed recorder leaves no footer).

`read_messages(path)` yields (topic, log_time_ns, payload) in file order by a linear scan
that stops cleanly at the first incomplete record; `summarize(path)` gives topics,
counts, duration and whether the file was cut short.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from groundstation.core.errors import UserError


@dataclass
class RecordingSummary:
    path: str
    counts: dict[str, int] = field(default_factory=dict)
    schemas: dict[str, str] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None
    truncated: bool = False
    problem: str = ""

    @property
    def messages(self) -> int:
        return sum(self.counts.values())

    @property
    def duration(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9


def _scan(path: str | Path, summary: RecordingSummary | None = None) -> Iterator[tuple[str, int, bytes]]:
    p = Path(path)
    try:
        f = open(p, "rb")
    except OSError as exc:
        raise UserError(f"{p}: cannot open recording: {exc.strerror or exc}") from None
    channels: dict[int, str] = {}
    schema_names: dict[int, str] = {}
    with f:
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                    if summary is not None:
                        summary.schemas[record.topic] = schema_names.get(record.schema_id, "")
                elif isinstance(record, Message):
                    yield channels.get(record.channel_id, f"#{record.channel_id}"), record.log_time, record.data
                elif isinstance(record, Schema):
                    schema_names[record.id] = record.name
        except (McapError, EOFError, ValueError, OSError, Exception) as exc:  # noqa: B014 - truncated tail
            if summary is None:
                return
            summary.truncated = True
            summary.problem = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
            if "magic" in summary.problem.lower() and not summary.counts:
                raise UserError(f"{p}: not an MCAP file") from None


def read_messages(path: str | Path, topics: set[str] | None = None) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log_time_ns, payload) of every complete message, in file order."""
    for topic, t, data in _scan(path):
        if topics is None or topic in topics:
            yield topic, t, data


def summarize(path: str | Path) -> RecordingSummary:
    s = RecordingSummary(path=str(path))
    for topic, t, _ in _scan(path, s):
        s.counts[topic] = s.counts.get(topic, 0) + 1
        s.start_ns = t if s.start_ns is None else min(s.start_ns, t)
        s.end_ns = t if s.end_ns is None else max(s.end_ns, t)
    return s
