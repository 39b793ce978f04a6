"""MCAP recording of bus traffic: one file per run, chunked, zstd, JSON with JSON Schemas.

Channels are the bus keys; each channel's schema is the JSON Schema of the key's message
type (`groundstation.bus.keys.Keys.message_type`), so Foxglove and `mcap` tools read the file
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
from typing import Any, BinaryIO, Callable

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Schema, Statistics

from groundstation.bus import messages
from groundstation.bus.keys import Keys

MAGIC = b"\x89MCAP0\r\n"
_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
_HEAD = np.dtype([("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("seq", "<u4"), ("log", "<u8"), ("pub", "<u8")])
_NO_VIEW, _POSE_VIEW, _VIEW = 0, 1, 2  # Foxglove view of a key: none, throttled, every message

# (bus key, payload, station->Unix offset s) -> [(topic, schema name, JSON schema, data)], e.g.
# groundstation.interop.foxglove_schemas.translate: the Foxglove view of a message
ViewFn = Callable[[str, bytes, float], list[tuple[str, str, Any, bytes]]]


class McapRecorder:
    """Thread-safe MCAP writer keyed by bus topic: `write(key, payload, log_time_ns)`."""

    def __init__(self, path: str | Path, keys: Keys, flush_interval: float = 0.5,
                 foxglove_offset: float | None = None, foxglove_pose_rate: float = 10.0,
                 view: ViewFn | None = None) -> None:
        """`foxglove_offset` (s, station time -> Unix time): also write the Foxglove-schema view
        of each message (`groundstation.interop.foxglove_schemas`), poses at most `foxglove_pose_rate` Hz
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
        self._route: dict[str, int] = {}  # bus key -> channel id
        # per channel id (grown with the channels): messages, Foxglove view kind, next pose view (s)
        self._per_channel = np.zeros(64, dtype=np.int64)
        self._view = np.zeros(64, dtype=np.int8)
        self._due = np.full(64, np.nan)
        self._posed = 0  # pose channels seen so far (their view slots)
        self._chunk_indexes: list[ChunkIndex] = []
        self._seq = 0
        self.count = 0
        self._t_first: int | None = None
        self._t_last = 0
        self._closed = False
        self._fox_offset = foxglove_offset if view is not None else None
        self._translate = view
        self._fox_period = 1.0 / foxglove_pose_rate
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
        if ch.id >= len(self._per_channel):
            grow = len(self._per_channel)
            self._per_channel = np.concatenate([self._per_channel, np.zeros(grow, dtype=np.int64)])
            self._view = np.concatenate([self._view, np.zeros(grow, dtype=np.int8)])
            self._due = np.concatenate([self._due, np.full(grow, np.nan)])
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
        """Messages that share one log time (a tick's), packed under one lock: the record headers
        of all of them in one numpy array, the buffer grown by one join."""
        t_ns = time.time_ns() if log_time_ns is None else int(log_time_ns)
        n = len(keys)
        if not n:
            return
        with self._lock:
            if self._closed:
                return
            route = self._route
            chs = [route.get(k) for k in keys]
            if None in chs:
                chs = [c if c is not None else self._route_key(k) for k, c in zip(keys, chs)]
            ch = np.array(chs, dtype=np.int64)
            head = np.empty(n, _HEAD)
            head["op"] = Opcode.MESSAGE
            head["len"] = np.fromiter(map(len, payloads), np.int64, n) + 22
            head["ch"] = ch
            head["seq"] = np.arange(self._seq + 1, self._seq + n + 1) & 0xFFFFFFFF
            head["log"] = t_ns
            head["pub"] = t_ns
            hb = head.tobytes()
            w = _HEAD.itemsize
            parts = [b""] * (2 * n)
            parts[0::2] = [hb[j:j + w] for j in range(0, n * w, w)]
            parts[1::2] = payloads
            self._buf += b"".join(parts)
            self._seq += n
            self.count += n
            np.add.at(self._per_channel, ch, 1)
            if self._t0 is None or t_ns < self._t0:
                self._t0 = t_ns
            if t_ns > self._t1:
                self._t1 = t_ns
            if self._fox_offset is not None:
                self._write_views(keys, payloads, ch, t_ns)
            self._feed()
            if time.monotonic() - self._chunk_started >= self._interval:
                self._end_chunk()

    def prepare(self, keys: list[str]) -> None:
        """Channels (and their schemas) for keys that will be written, ahead of the first message."""
        with self._lock:
            for key in keys:
                if key not in self._route:
                    self._route_key(key)

    def _route_key(self, key: str) -> int:
        ch = self._route[key] = self._channel(key)
        self._view[ch] = self._view_kind(key)
        return ch

    def _write_views(self, keys: list[str], payloads: list[bytes], ch: np.ndarray, t_ns: int) -> None:
        """Foxglove views: every message of the keys that have one, poses at most `foxglove_pose_rate`
        per drone with the drones staggered over the period (a few views per tick, not all in one)."""
        kind = self._view[ch]
        if not kind.any():
            return
        t, period = t_ns / 1e9, self._fox_period
        due = self._due[ch]
        new = (kind == _POSE_VIEW) & np.isnan(due)
        if new.any():  # first pose of a drone: its slot in the period
            slots = (np.arange(new.sum()) + self._posed) % 10
            self._posed += int(new.sum())
            due[new] = t + slots * period / 10
            self._due[ch[new]] = due[new]
        fire = (kind == _VIEW) | ((kind == _POSE_VIEW) & (t + 1e-6 >= due))
        for j in np.flatnonzero(fire):
            c = ch[j]
            if kind[j] == _POSE_VIEW:
                nxt = self._due[c] + period
                self._due[c] = nxt if nxt > t else t + period
            self._write_foxglove(keys[j], payloads[j], t_ns)

    def _add(self, ch: int, data: bytes, t_ns: int) -> None:
        self._seq += 1
        self._buf += _MSG_HEAD.pack(Opcode.MESSAGE, 22 + len(data), ch, self._seq & 0xFFFFFFFF, t_ns, t_ns)
        self._buf += data
        self._per_channel[ch] += 1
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

    def _write_foxglove(self, key: str, payload: bytes, t_ns: int) -> None:
        try:
            derived = self._translate(key, payload, self._fox_offset)  # type: ignore[misc, arg-type]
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
            Statistics(attachment_count=0, channel_count=len(self._channel_records), channel_message_counts={
                           c.id: int(self._per_channel[c.id]) for c in self._channel_records if self._per_channel[c.id]},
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
