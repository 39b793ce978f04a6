"""MCAP recording of bus traffic: one file per run, chunked, zstd, JSON with JSON Schemas.

Channels are the bus keys; each channel's schema is the JSON Schema of the key's message
type (`groundstation.keys.Keys.message_type`), so Foxglove and `mcap` tools read the file
as is. Built for the fleet loop's rate (15,000 messages/s for 50 drones): `write_many`
packs a tick's message records (a couple of microseconds each) and feeds them to a
streaming zstd frame; every `flush_interval` seconds the frame becomes one chunk record
in the file, so a killed process loses at most that much. `close()` adds the summary (schemas,
channels, chunk indexes, statistics) and the footer; a file without them (a kill) is
still read by a linear scan (`recording_reader`).
"""
from __future__ import annotations

import io
import json
import struct
import threading
import time
from pathlib import Path
from typing import BinaryIO

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Schema, Statistics

from . import messages
from .keys import Keys

MAGIC = b"\x89MCAP0\r\n"
_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
_NO_VIEW, _POSE_VIEW, _VIEW = 0, 1, 2  # Foxglove view of a key: none, throttled, every message


class McapRecorder:
    """Thread-safe MCAP writer keyed by bus topic: `write(key, payload, log_time_ns)`."""

    def __init__(self, path: str | Path, keys: Keys, flush_interval: float = 0.5,
                 foxglove_offset: float | None = None, foxglove_pose_rate: float = 10.0) -> None:
        """`foxglove_offset` (s, station time -> Unix time): also write the Foxglove-schema view
        of each message (`groundstation.foxglove_schemas`), poses at most `foxglove_pose_rate` Hz
        per drone, so a recording shows in Foxglove as the live view does. None: off."""
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: BinaryIO = open(self.path, "wb")
        self._keys = keys
        self._lock = threading.Lock()  # buffers, channels, counters, the file
        self._buf = bytearray()
        self._meta = bytearray()  # schema and channel records not yet in the file
        self._t0: int | None = None
        self._t1 = 0
        self._schemas: dict[str, Schema] = {}
        self._schema_of_type: dict[type | None, int] = {}
        self._channels: dict[str, int] = {}
        self._channel_records: list[Channel] = []
        self._counts: dict[int, int] = {}
        self._route: dict[str, tuple[int, int]] = {}  # key -> (channel id, view kind)
        self._chunk_indexes: list[ChunkIndex] = []
        self._seq = 0
        self.count = 0
        self._t_first: int | None = None
        self._t_last = 0
        self._closed = False
        self._fox_offset = foxglove_offset
        self._fox_period = 1.0 / foxglove_pose_rate
        self._fox_due: dict[str, float] = {}  # pose key -> next time (s) its view is written
        self._zstd = zstandard.ZstdCompressor(level=3)
        self._zc = self._zstd.compressobj()  # the current chunk's zstd frame
        self._zbuf = bytearray()  # its compressed bytes so far
        self._raw = 0  # its uncompressed size
        self._chunk_started = time.monotonic()
        head = RecordBuilder()
        Header(profile="", library="groundstation").write(head)
        self._file.write(MAGIC + head.end())
        self._file.flush()
        self._stop = threading.Event()
        self._interval = flush_interval
        self._thread = threading.Thread(target=self._run, name="mcap-flush", daemon=True)
        self._thread.start()

    # ---- channels ---------------------------------------------------------------------------
    def _schema_id(self, name: str, schema: dict) -> int:
        s = self._schemas.get(name)
        if s is None:
            s = Schema(id=len(self._schemas) + 1, name=name, encoding="jsonschema", data=json.dumps(schema).encode())
            self._schemas[name] = s
            rb = RecordBuilder()
            s.write(rb)
            self._meta += rb.end()
        return s.id

    def _new_channel(self, topic: str, schema_id: int) -> int:
        ch = Channel(id=len(self._channel_records) + 1, topic=topic, message_encoding="json", schema_id=schema_id,
                     metadata={})
        self._channel_records.append(ch)
        self._channels[topic] = ch.id
        rb = RecordBuilder()
        ch.write(rb)
        self._meta += rb.end()
        return ch.id

    def _channel(self, key: str) -> int:
        ch = self._channels.get(key)
        if ch is not None:
            return ch
        tp = self._keys.message_type(key)
        sid = 0 if tp is None else self._schema_id(messages.type_name(tp), messages.json_schema(tp))
        return self._new_channel(key, sid)

    # ---- writing ----------------------------------------------------------------------------
    def write(self, key: str, payload: bytes, log_time_ns: int | None = None) -> None:
        self.write_many([key], [payload], log_time_ns)

    def write_many(self, keys: list[str], payloads: list[bytes], log_time_ns: int | None = None) -> None:
        """Messages that share one log time (a tick's), packed under one lock."""
        t_ns = time.time_ns() if log_time_ns is None else int(log_time_ns)
        with self._lock:
            if self._closed:
                return
            route, head, buf, counts, seq = self._route, _MSG_HEAD.pack, self._buf, self._counts, self._seq
            views = []
            for key, data in zip(keys, payloads):
                r = route.get(key)
                if r is None:
                    r = route[key] = (self._channel(key), self._view_kind(key))
                ch = r[0]
                seq += 1
                buf += head(Opcode.MESSAGE, 22 + len(data), ch, seq & 0xFFFFFFFF, t_ns, t_ns)
                buf += data
                counts[ch] = counts.get(ch, 0) + 1
                if r[1] and (r[1] == _VIEW or self._pose_view_due(key, t_ns)):
                    views.append((key, data))
            self.count += seq - self._seq
            self._seq = seq
            if self._t0 is None or t_ns < self._t0:
                self._t0 = t_ns
            if t_ns > self._t1:
                self._t1 = t_ns
            for key, data in views:
                self._write_foxglove(key, data, t_ns)
            self._feed()
            if time.monotonic() - self._chunk_started >= self._interval:
                self._end_chunk()

    def _add(self, ch: int, data: bytes, t_ns: int) -> None:
        self._seq += 1
        self._buf += _MSG_HEAD.pack(Opcode.MESSAGE, 22 + len(data), ch, self._seq & 0xFFFFFFFF, t_ns, t_ns)
        self._buf += data
        self._counts[ch] = self._counts.get(ch, 0) + 1
        self.count += 1

    def _view_kind(self, key: str) -> int:
        """Whether a key gets a Foxglove view: no (state and setpoint plot as they are; commands),
        throttled (poses), every message (paths, events, coverage, arena...)."""
        if self._fox_offset is None:
            return _NO_VIEW
        tail = key.rsplit("/", 1)[-1]
        if tail in ("state", "setpoint") or key.endswith("/cmd") or key.endswith("/reply"):
            return _NO_VIEW
        return _POSE_VIEW if tail == "pose" else _VIEW

    def _pose_view_due(self, key: str, t_ns: int) -> bool:
        """Poses at most `foxglove_pose_rate` per drone, the drones staggered over the period
        (a few views per tick instead of all of them in one)."""
        t, period = t_ns / 1e9, self._fox_period
        due = self._fox_due.get(key)
        if due is None:
            due = t + (len(self._fox_due) % 10) * period / 10
        if t + 1e-6 < due:
            self._fox_due[key] = due
            return False
        self._fox_due[key] = due + period if due + period > t else t + period
        return True

    def _write_foxglove(self, key: str, payload: bytes, t_ns: int) -> None:
        from .foxglove_schemas import translate

        try:
            derived = translate(key, payload, self._fox_offset)
        except Exception:  # a view that cannot be drawn must never cost the raw recording
            return
        for topic, schema_name, schema, data in derived:
            ch = self._channels.get(topic)
            if ch is None:
                ch = self._new_channel(topic, self._schema_id(schema_name, schema))
            self._add(ch, data, t_ns)

    # ---- flushing ---------------------------------------------------------------------------
    # The writer thread compresses as it goes (a few tens of microseconds per tick) and ends a
    # chunk once `flush_interval` has passed; a compressor thread would hold the GIL at moments
    # the fleet loop needs it (seen as 5 ms tick spikes). The background thread only flushes
    # when nobody has written for a while (the last messages before an idle spell).
    def _feed(self) -> None:
        if self._buf:
            self._raw += len(self._buf)
            self._zbuf += self._zc.compress(bytes(self._buf))
            self._buf = bytearray()

    def _end_chunk(self) -> None:
        """Write pending channel records and the current chunk (caller holds the lock)."""
        self._chunk_started = time.monotonic()
        if self._file.closed:
            return
        if self._meta:
            self._file.write(bytes(self._meta))
            self._meta = bytearray()
        if self._raw:
            compressed = bytes(self._zbuf + self._zc.flush())
            t0, t1, size = self._t0 or 0, self._t1, self._raw
            self._zc, self._zbuf, self._raw = self._zstd.compressobj(), bytearray(), 0
            self._t0, self._t1 = None, 0
            start = self._file.tell()
            rb = RecordBuilder()
            Chunk(compression="zstd", data=compressed, message_start_time=t0, message_end_time=t1,
                  uncompressed_crc=0, uncompressed_size=size).write(rb)
            record = rb.end()
            self._file.write(record)
            self._chunk_indexes.append(ChunkIndex(
                chunk_length=len(record), chunk_start_offset=start, compression="zstd",
                compressed_size=len(compressed), message_end_time=t1, message_index_length=0,
                message_index_offsets={}, message_start_time=t0, uncompressed_size=size))
            self._t_first = t0 if self._t_first is None else min(self._t_first, t0)
            self._t_last = max(self._t_last, t1)
        self._file.flush()

    def _run(self) -> None:
        while not self._stop.wait(self._interval / 4):
            with self._lock:
                if not self._closed and (self._buf or self._raw or self._meta) and \
                        time.monotonic() - self._chunk_started >= self._interval:
                    self._feed()
                    self._end_chunk()

    def flush(self) -> None:
        """Write what is buffered as one compressed chunk (and pending channel records)."""
        with self._lock:
            self._feed()
            self._end_chunk()

    def close(self) -> None:
        """Last chunk, then the summary section and the footer."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._stop.set()
        self._thread.join(timeout=5.0)
        with self._lock:
            self._feed()
            self._end_chunk()
            rb = RecordBuilder()
            DataEnd(data_section_crc=0).write(rb)
            self._file.write(rb.end())
            summary_start = self._file.tell()
            rb = RecordBuilder()
            for s in self._schemas.values():
                s.write(rb)
            for ch in self._channel_records:
                ch.write(rb)
            Statistics(attachment_count=0, channel_count=len(self._channel_records), channel_message_counts=self._counts,
                       chunk_count=len(self._chunk_indexes), message_count=self.count, metadata_count=0,
                       message_start_time=self._t_first or 0, message_end_time=self._t_last,
                       schema_count=len(self._schemas)).write(rb)
            for ci in self._chunk_indexes:
                ci.write(rb)
            Footer(summary_start=summary_start, summary_offset_start=0, summary_crc=0).write(rb)
            self._file.write(rb.end() + MAGIC)
            self._file.close()


def recording_path(folder: str | Path, stem: str = "run") -> Path:
    """`folder/<stem>-YYYYmmdd-HHMMSS.mcap`, made unique with a counter if needed."""
    folder = Path(folder)
    base = f"{stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    p = folder / f"{base}.mcap"
    k = 1
    while p.exists():
        p = folder / f"{base}-{k}.mcap"
        k += 1
    return p


__all__ = ["McapRecorder", "recording_path", "io"]
