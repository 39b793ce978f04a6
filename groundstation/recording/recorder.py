"""MCAP recording of bus traffic: one file per run, chunked, zstd, JSON with JSON Schemas.

Channels are the bus keys; each channel's schema is the JSON Schema of the key's message
type (`groundstation.bus.keys.Keys.message_type`), so Foxglove and `mcap` tools read the file
as is. Built for the fleet loop's rate (15,000 messages/s for 50 drones): `write_many`
packs a tick's message records (a couple of microseconds each) and feeds them to a
streaming zstd frame; at least every `flush_interval` seconds the frame becomes one chunk,
handed to the recorder's writer thread, which adds the chunk's CRC and its message indexes
(one MessageIndex record per channel) and writes both, so a killed process loses at most
`flush_interval` of messages. `close()` adds the summary (schemas, channels, statistics,
chunk indexes, summary offsets), the data-section and summary CRCs and the footer: what
any conforming reader (the `mcap` package's readers, `@mcap/core` in Foxglove) expects.
A file without them (a kill) is still read by a linear scan (`recording.reader`) and made
whole again by `recording.recover`.

Recording never fails flight: all file writes happen in the writer thread. A write error
(disk full, file system gone) stops the recording there: the recorder drops everything
after it, `failed` holds the one-line reason and `on_error(reason)` is called once (the
station turns it into an alert); `write_many` in the loop thread never raises.
"""
from __future__ import annotations

import errno
import json
import logging
import os
import queue
import struct
import tempfile
import threading
import time
import zlib
from pathlib import Path
from typing import Any, Callable, Collection

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, DataEnd, Header, Schema, Statistics, SummaryOffset

from groundstation.bus import messages
from groundstation.bus.keys import Keys

log = logging.getLogger(__name__)
MAGIC = b"\x89MCAP0\r\n"
_HEAD = np.dtype([("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("seq", "<u4"), ("log", "<u8"), ("pub", "<u8")])
_INDEX_ENTRY = np.dtype([("t", "<u8"), ("off", "<u8")])
_INDEX_HEAD = np.dtype([("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("n", "<u4")])  # a MessageIndex record's 15 bytes
_CHUNK_HEAD = struct.Struct("<BQQQQII")  # opcode, length, start, end, uncompressed size, crc, len("zstd")
_FOOTER_HEAD = struct.Struct("<BQQQ")  # opcode, length, summary start, summary offset start (what the CRC covers)
_NO_VIEW, _POSE_VIEW, _VIEW = 0, 1, 2  # Foxglove view of a key: none, throttled, every message
CHUNK_EARLY = 0.9  # a chunk ends once 90 % of flush_interval passed: a kill loses at most flush_interval
MAX_BACKLOG = 256 << 20  # bytes of finished chunks waiting for a slow disk before recording gives up
# zstd level of the chunks. 1, not 3: on a 50-drone recording's chunks (0.5 s of 100 Hz ticks) it
# compresses as well (ratio 8.2 vs 8.0) and costs ~30 % less CPU per tick, most of it because its
# small tables stay in cache between one tick's compress call and the next (level 3's do not)
ZSTD_LEVEL = 1
MAX_BATCHES = 16  # key lists whose channels `write_many` keeps (a tick's keys repeat tick after tick)

# (bus key, payload, station->Unix offset s) -> [(topic, schema name, JSON schema, data)], e.g.
# groundstation.interop.foxglove_schemas.translate: the Foxglove view of a message. A view function
# may name the message types it draws in a `message_types` attribute (translate does): keys of any
# other known type then get no view work at all (it would draw nothing for them anyway).
ViewFn = Callable[[str, bytes, float], list[tuple[str, str, Any, bytes]]]


def write_all(fd: int, data: bytes | bytearray | memoryview) -> None:
    """os.write until every byte is out (a write to a nearly full disk may be partial before ENOSPC)."""
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        if n <= 0:
            raise OSError(errno.EIO, "write returned 0")
        view = view[n:]


def describe_os_error(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror + (f" ({errno.errorcode.get(exc.errno, exc.errno)})" if exc.errno else "")
    return f"{type(exc).__name__}: {exc}"


class _Chunk:
    """A finished chunk on its way from the loop thread to the writer thread."""

    __slots__ = ("compressed", "pieces", "index", "t0", "t1", "size")

    def __init__(self, compressed: bytes, pieces: list[bytes], index: list[tuple[np.ndarray, np.ndarray, int]],
                 t0: int, t1: int, size: int) -> None:
        self.compressed, self.pieces, self.index = compressed, pieces, index
        self.t0, self.t1, self.size = t0, t1, size


class _Batch:
    """What `write_many` works out once for a list of keys it is given again and again (a tick's)."""

    __slots__ = ("ch", "viewed", "vch", "every", "pose", "dated")

    def __init__(self, ch: np.ndarray, view: np.ndarray) -> None:
        self.ch = ch  # channel of each message
        kind = view[ch]
        self.viewed = np.flatnonzero(kind)  # positions of the messages whose key has a Foxglove view
        self.vch = ch[self.viewed]
        self.every = kind[self.viewed] == _VIEW  # views of every message
        self.pose = kind[self.viewed] == _POSE_VIEW  # views throttled to the pose view's rate
        self.dated = False  # every throttled channel has its next view's time


class McapRecorder:
    """Thread-safe MCAP writer keyed by bus topic: `write(key, payload, log_time_ns)`."""

    def __init__(self, path: str | Path, keys: Keys, flush_interval: float = 0.5,
                 foxglove_offset: float | None = None, foxglove_pose_rate: float = 10.0,
                 view: ViewFn | None = None, on_error: Callable[[str], None] | None = None,
                 write: Callable[[int, bytes | bytearray | memoryview], None] = write_all,
                 view_types: Collection[str] | None = None) -> None:
        """`foxglove_offset` (s, station time -> Unix time): also write the Foxglove-schema view
        of each message (`view`, e.g. `groundstation.interop.foxglove_schemas.translate`), poses at most
        `foxglove_pose_rate` Hz per drone, so a recording shows in Foxglove as the live view does. None: off.
        `on_error(reason)`: called once, from the writer thread, when a write fails and recording stops.
        `write(fd, data)`: how bytes reach the file (tests inject a failing one). `view_types`: the message
        types `view` draws (default: its `message_types` attribute, if any; None: any key may have a
        view); a key whose message type is known and not one of them gets none. Opening the file and
        writing its header happen here: an unwritable folder raises OSError to the caller."""
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._write_fn = write
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        head = RecordBuilder()
        Header(profile="", library="groundstation").write(head)
        first = MAGIC + head.end()
        try:
            write(self._fd, first)
        except BaseException:
            os.close(self._fd)
            raise
        self._keys = keys
        self._lock = threading.Lock()  # buffers, channels, counters
        self._buf = bytearray()
        self._meta = bytearray()  # schema and channel records not yet in the file
        self._t0: int | None = None
        self._t1 = 0
        self._schemas: dict[str, Schema] = {}
        self._channels: dict[str, int] = {}
        self._channel_records: list[Channel] = []
        self._route: dict[str, int] = {}  # bus key -> channel id
        self._batches: dict[tuple[str, ...], _Batch] = {}  # key lists seen before
        self._slices: dict[int, list[slice]] = {}  # the record headers' places in `_pack`'s header block, by count
        # per channel id (grown with the channels): messages, Foxglove view kind, next pose view (s)
        self._per_channel = np.zeros(64, dtype=np.int64)
        self._view = np.zeros(64, dtype=np.int8)
        self._due = np.full(64, np.nan)
        self._posed = 0  # pose channels seen so far (their view slots)
        self._passthrough: dict[int, int] = {}  # channel -> its view's channel, where the view is the payload as is
        self._seq = 0
        self.count = 0
        self._t_first: int | None = None
        self._t_last = 0
        self._closed = False
        self.failed: str | None = None  # why recording stopped, once a write failed
        self._on_error = on_error
        self._fox_offset = foxglove_offset if view is not None else None
        self._translate = view
        types = getattr(view, "message_types", None) if view_types is None else view_types
        self._view_types = None if types is None else frozenset(types)
        self._fox_period = 1.0 / foxglove_pose_rate
        self._zstd = zstandard.ZstdCompressor(level=ZSTD_LEVEL)
        self._zc = self._zstd.compressobj()  # the current chunk's zstd frame
        self._zbuf = bytearray()  # its compressed bytes so far
        self._raw = 0  # its uncompressed bytes fed to the frame
        self._pos = 0  # its uncompressed bytes including the buffer not yet fed (message offsets)
        self._pieces: list[bytes] = []  # its uncompressed bytes (the writer thread computes the CRC)
        self._index: list[tuple[np.ndarray, np.ndarray, int]] = []  # (channel ids, offsets, log time) per write_many
        self._chunk_started = time.monotonic()
        self._backlog = 0  # bytes queued for the writer thread
        # writer thread state
        self._offset = len(first)
        self._data_crc = zlib.crc32(first)
        self._chunk_indexes: list[ChunkIndex] = []
        self._jobs: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._interval = flush_interval
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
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
        of all of them in one numpy array, the buffer grown by one join. Never raises."""
        t_ns = time.time_ns() if log_time_ns is None else int(log_time_ns)
        n = len(keys)
        if not n:
            return
        with self._lock:
            if self._closed:
                return
            try:
                self._write_many(keys, payloads, n, t_ns)
            except Exception as exc:  # a recorder bug must not reach the loop: recording stops instead
                self._give_up(f"recording stopped: {type(exc).__name__}: {exc}")

    def _write_many(self, keys: list[str], payloads: list[bytes], n: int, t_ns: int) -> None:
        key = tuple(keys) if n > 8 else None  # a tick's keys: the same list tick after tick
        batch = self._batches.get(key) if key is not None else None
        if batch is None:
            route = self._route
            chs = [route.get(k) for k in keys]
            if None in chs:
                chs = [c if c is not None else self._route_key(k) for k, c in zip(keys, chs)]
            batch = _Batch(np.array(chs, dtype=np.int64), self._view)
            if key is not None:
                if len(self._batches) >= MAX_BATCHES:
                    self._batches.clear()
                self._batches[key] = batch
        ch = batch.ch
        if self._fox_offset is not None and len(batch.viewed):
            views = self._write_views(keys, payloads, batch, t_ns)
            if views is not None:  # the views' records right after the messages', as one pack
                ch = np.concatenate([ch, np.array(views[0], dtype=np.int64)])
                payloads = payloads + views[1]
        self._pack(ch, payloads, t_ns)
        if self._t0 is None or t_ns < self._t0:
            self._t0 = t_ns
        if t_ns > self._t1:
            self._t1 = t_ns
        self._feed()
        if time.monotonic() - self._chunk_started >= self._interval * CHUNK_EARLY:
            self._end_chunk()

    def _pack(self, ch: np.ndarray, payloads: list[bytes], t_ns: int) -> None:
        """Message records of one log time into the buffer: headers as one numpy array, one join;
        their channels and offsets noted for the chunk's message indexes."""
        n = len(payloads)
        head = np.empty(n, _HEAD)
        head["op"] = Opcode.MESSAGE
        lengths = np.fromiter(map(len, payloads), np.int64, n) + 22
        head["len"] = lengths
        head["ch"] = ch
        head["seq"] = np.arange(self._seq + 1, self._seq + n + 1) & 0xFFFFFFFF
        head["log"] = t_ns
        head["pub"] = t_ns
        hb = head.tobytes()
        w = _HEAD.itemsize
        at = self._slices.get(n)
        if at is None:
            if len(self._slices) > 64:
                self._slices.clear()
            at = self._slices[n] = [slice(j, j + w) for j in range(0, n * w, w)]
        parts = [b""] * (2 * n)
        parts[0::2] = map(hb.__getitem__, at)
        parts[1::2] = payloads
        self._buf += b"".join(parts)
        ends = np.cumsum(lengths + 9)  # record = opcode + length + content
        self._index.append((ch, self._pos + ends - (lengths + 9), t_ns))
        self._pos += int(ends[-1])
        self._seq += n
        self.count += n
        self._per_channel[:ch.max() + 1] += np.bincount(ch)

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

    def _write_views(self, keys: list[str], payloads: list[bytes], batch: _Batch,
                     t_ns: int) -> tuple[list[int], list[bytes]] | None:
        """Foxglove views (channels, payloads; None for none): every message of the keys that have
        one, poses at most `foxglove_pose_rate` per drone with the drones staggered over the period
        (a few views per tick, not all in one)."""
        ch, pose = batch.vch, batch.pose
        t, period = t_ns / 1e9, self._fox_period
        due = self._due[ch]
        if not batch.dated:
            new = pose & np.isnan(due)
            if new.any():  # first pose of a drone: its slot in the period
                slots = (np.arange(new.sum()) + self._posed) % 10
                self._posed += int(new.sum())
                due[new] = t + slots * period / 10
                self._due[ch[new]] = due[new]
            batch.dated = True
        fired = np.flatnonzero(batch.every | (pose & (t + 1e-6 >= due)))
        if not len(fired):
            return None
        throttled = ch[fired[pose[fired]]]
        if len(throttled):
            nxt = self._due[throttled] + period
            self._due[throttled] = np.where(nxt > t, nxt, t + period)
        passthrough = self._passthrough
        out_ch: list[int] = []
        out_data: list[bytes] = []
        for j, c in zip(batch.viewed[fired].tolist(), ch[fired].tolist()):
            dst = passthrough.get(c)
            if dst is not None:  # the view is the message itself under another topic (states): no parsing
                out_ch.append(dst)
                out_data.append(payloads[j])
            else:
                self._write_foxglove(keys[j], payloads[j], c, out_ch, out_data)
        return (out_ch, out_data) if out_ch else None

    def _view_kind(self, key: str) -> int:
        """Whether a key gets a Foxglove view: no (setpoints; commands), throttled to the pose view's
        rate (poses, states: the layout's plots read /drones/<name>/state in recordings as live),
        every message (paths, events, coverage, arena, alerts...)."""
        if self._fox_offset is None:
            return _NO_VIEW
        tail = key.rsplit("/", 1)[-1]
        if tail == "setpoint" or key.endswith("/cmd") or key.endswith("/reply"):
            return _NO_VIEW
        tp = self._keys.message_type(key) if self._view_types is not None else None
        if tp is not None and messages.type_name(tp) not in self._view_types:  # type: ignore[operator]
            return _NO_VIEW  # e.g. the fleet's telemetry: the view would parse it every tick to draw nothing
        return _POSE_VIEW if tail in ("pose", "state") else _VIEW

    def _write_foxglove(self, key: str, payload: bytes, source: int, out_ch: list[int], out_data: list[bytes]) -> None:
        try:
            derived = self._translate(key, payload, self._fox_offset)  # type: ignore[misc, arg-type]
        except Exception:  # a view that cannot be drawn must never cost the raw recording
            return
        for topic, schema_name, schema, data in derived:
            ch = self._channels.get(topic)
            if ch is None:
                ch = self._new_channel(topic, self._schema_id(schema_name, schema))
            out_ch.append(ch)
            out_data.append(data)
        if len(derived) == 1 and derived[0][3] is payload and key.endswith("/state"):
            self._passthrough[source] = self._channels[derived[0][0]]  # a state's view: the state itself

    # ---- chunks (loop side) --------------------------------------------------------------
    # The writing thread compresses as it goes (a few tens of microseconds per tick) and ends a
    # chunk once `flush_interval` has (nearly) passed; a compressor thread would hold the GIL at
    # moments the fleet loop needs it (seen as 5 ms tick spikes). The writer thread gets finished
    # chunks: it computes their CRC and message indexes and does every file write.
    def _feed(self) -> None:
        if self._buf:
            piece = bytes(self._buf)
            self._raw += len(piece)
            self._zbuf += self._zc.compress(piece)
            self._pieces.append(piece)
            self._buf = bytearray()

    def _end_chunk(self) -> None:
        """Hand pending channel records and the current chunk to the writer (caller holds the lock)."""
        self._chunk_started = time.monotonic()
        if self._meta:
            self._queue(bytes(self._meta))
            self._meta = bytearray()
        if self._raw:
            chunk = _Chunk(bytes(self._zbuf + self._zc.flush()), self._pieces, self._index,
                           self._t0 or 0, self._t1, self._raw)
            self._zc, self._zbuf, self._raw, self._pos = self._zstd.compressobj(), bytearray(), 0, 0
            self._pieces, self._index = [], []
            self._t0, self._t1 = None, 0
            self._t_first = chunk.t0 if self._t_first is None else min(self._t_first, chunk.t0)
            self._t_last = max(self._t_last, chunk.t1)
            self._queue(chunk)

    def _queue(self, job: bytes | _Chunk) -> None:
        size = len(job) if isinstance(job, bytes) else len(job.compressed) + job.size
        if self._backlog + size > MAX_BACKLOG:
            self._give_up(f"{self.path}: recording stopped: the disk is too slow ({self._backlog >> 20} MiB waiting)")
            return
        self._backlog += size
        self._jobs.put(job)

    def _give_up(self, reason: str) -> None:
        """Stop recording (caller holds the lock); the writer thread reports it."""
        self._closed = True
        self._jobs.put(("fail", reason))

    # ---- the writer thread ------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            try:
                job = self._jobs.get(timeout=self._interval / 4)
            except queue.Empty:
                self._idle_flush()
                continue
            if job is None:
                return
            if isinstance(job, tuple):  # ("fail", reason) | ("sync", event) | ("finish", summary inputs)
                if job[0] == "sync":
                    job[1].set()
                    continue
                if job[0] == "fail":
                    self._fail(job[1])
                    continue
            if self.failed is not None:
                continue
            try:
                if isinstance(job, bytes):
                    self._put(job)
                elif isinstance(job, _Chunk):
                    self._write_chunk(job)
                else:
                    self._finish(*job[1:])
            except Exception as exc:
                self._fail(f"{self.path}: recording stopped: {describe_os_error(exc)}")
            finally:
                if isinstance(job, bytes):
                    self._backlog -= len(job)
                elif isinstance(job, _Chunk):
                    self._backlog -= len(job.compressed) + job.size

    def _idle_flush(self) -> None:
        """The last messages before an idle spell go out after `flush_interval` all the same."""
        with self._lock:
            if not self._closed and (self._buf or self._raw or self._meta) and \
                    time.monotonic() - self._chunk_started >= self._interval * CHUNK_EARLY:
                try:
                    self._feed()
                    self._end_chunk()
                except Exception as exc:
                    self._give_up(f"recording stopped: {type(exc).__name__}: {exc}")

    def _put(self, data: bytes | bytearray) -> None:
        self._write_fn(self._fd, data)
        self._data_crc = zlib.crc32(data, self._data_crc)
        self._offset += len(data)

    def _write_chunk(self, c: _Chunk) -> None:
        """CRC, message indexes, one write. Vectorised, and the GIL is given up between the steps
        (the CRC of each tick's piece releases it too): the loop thread never waits behind this
        thread for a whole switch interval."""
        crc = 0
        for piece in c.pieces:
            crc = zlib.crc32(piece, crc)
        time.sleep(0)
        content = 8 + 8 + 8 + 4 + 4 + 4 + 8 + len(c.compressed)
        record = _CHUNK_HEAD.pack(Opcode.CHUNK, content, c.t0, c.t1, c.size, crc, 4) + b"zstd" + \
            struct.pack("<Q", len(c.compressed)) + c.compressed
        index, offsets = self._message_indexes(c, self._offset + len(record))
        time.sleep(0)
        start = self._offset
        self._put(record)
        self._put(index)
        self._chunk_indexes.append(ChunkIndex(
            chunk_length=len(record), chunk_start_offset=start, compression="zstd",
            compressed_size=len(c.compressed), message_end_time=c.t1, message_index_length=len(index),
            message_index_offsets=offsets, message_start_time=c.t0, uncompressed_size=c.size))

    @staticmethod
    def _message_indexes(c: _Chunk, at: int) -> tuple[bytes, dict[int, int]]:
        """The MessageIndex records after a chunk that starts at file offset `at`: one per channel
        (channel order), entries (log time, offset in the uncompressed chunk) sorted by time."""
        ch = np.concatenate([a for a, _, _ in c.index])
        off = np.concatenate([b for _, b, _ in c.index])
        t = np.repeat(np.array([t for _, _, t in c.index], dtype=np.int64), [len(a) for a, _, _ in c.index])
        order = np.lexsort((off, t, ch))
        ch, t, off = ch[order], t[order], off[order]
        ids, first, counts = np.unique(ch, return_index=True, return_counts=True)
        n, k = len(ch), len(ids)
        head_at = first * 16 + np.arange(k) * 15  # byte position of each record in the block
        out = np.empty(15 * k + 16 * n, dtype=np.uint8)
        heads = np.empty(k, _INDEX_HEAD)
        heads["op"] = Opcode.MESSAGE_INDEX
        heads["len"] = 6 + 16 * counts
        heads["ch"] = ids
        heads["n"] = 16 * counts
        out[(head_at[:, None] + np.arange(15)).ravel()] = heads.view(np.uint8)
        entries = np.empty(n, _INDEX_ENTRY)
        entries["t"] = t
        entries["off"] = off
        rank = np.arange(n) - np.repeat(first, counts)
        entry_at = np.repeat(head_at + 15, counts) + rank * 16
        out[(entry_at[:, None] + np.arange(16)).ravel()] = entries.view(np.uint8)
        return out.tobytes(), dict(zip(ids.tolist(), (at + head_at).tolist()))

    def _finish(self, schemas: list[Schema], channels: list[Channel], stats: Statistics) -> None:
        """DataEnd (data-section CRC), the summary (schemas, channels, statistics, chunk indexes),
        summary offsets, the footer (summary CRC), the closing magic."""
        rb = RecordBuilder()
        DataEnd(data_section_crc=self._data_crc).write(rb)
        self._put(rb.end())
        summary_start = self._offset
        rb = RecordBuilder()
        groups: list[SummaryOffset] = []

        def group(opcode: int, records: list) -> None:
            if records:
                at = rb.count
                for r in records:
                    r.write(rb)
                groups.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + at, group_length=rb.count - at))

        stats.chunk_count = len(self._chunk_indexes)
        group(Opcode.SCHEMA, schemas)
        group(Opcode.CHANNEL, channels)
        group(Opcode.STATISTICS, [stats])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        offset_start = summary_start + rb.count
        for g in groups:
            g.write(rb)
        summary = rb.end()
        crc = zlib.crc32(_FOOTER_HEAD.pack(Opcode.FOOTER, 20, summary_start, offset_start), zlib.crc32(summary))
        self._put(summary + _FOOTER_HEAD.pack(Opcode.FOOTER, 20, summary_start, offset_start) + struct.pack("<I", crc)
                  + MAGIC)
        os.close(self._fd)
        self._fd = -1

    def _fail(self, reason: str) -> None:
        if self.failed is not None:
            return
        self.failed = reason
        self._closed = True
        log.error("%s", reason)
        if self._fd >= 0:
            try:
                os.close(self._fd)
            except OSError:
                pass
            self._fd = -1
        if self._on_error is not None:
            try:
                self._on_error(reason)
            except Exception:
                log.exception("recording error callback failed")

    # ---- flush and close --------------------------------------------------------------------
    def flush(self, timeout: float = 10.0) -> None:
        """Write what is buffered as one compressed chunk (and pending channel records); returns
        once the writer thread has written it."""
        with self._lock:
            if not self._closed:
                self._feed()
                self._end_chunk()
        done = threading.Event()
        self._jobs.put(("sync", done))
        done.wait(timeout)

    def close(self, timeout: float = 30.0) -> None:
        """Last chunk, then the summary section and the footer; waits for the writer thread."""
        with self._lock:
            if self._closed:
                finish = None
            else:
                self._closed = True
                self._feed()
                self._end_chunk()
                counts = {c.id: int(self._per_channel[c.id]) for c in self._channel_records if self._per_channel[c.id]}
                stats = Statistics(attachment_count=0, channel_count=len(self._channel_records),
                                   channel_message_counts=counts, chunk_count=0, message_count=self.count,
                                   metadata_count=0, message_start_time=self._t_first or 0,
                                   message_end_time=self._t_last, schema_count=len(self._schemas))
                finish = ("finish", list(self._schemas.values()), list(self._channel_records), stats)
        if finish is not None:
            self._jobs.put(finish)
        self._jobs.put(None)
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout)


def folder_problem(folder: str | Path) -> str | None:
    """Why no recording can be written in `folder` (None: one can). Leaves nothing behind: it probes
    the folder with a temporary file, or, when the folder does not exist yet, the nearest existing
    parent (where the recorder would create it)."""
    probe = Path(folder)
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    if not probe.is_dir():
        return f"{probe} is not a folder"
    try:
        fd, name = tempfile.mkstemp(dir=probe, prefix=".groundstation-probe-")
        os.close(fd)
        os.unlink(name)
    except OSError as exc:
        return f"cannot write in {probe} ({describe_os_error(exc)})"
    return None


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


__all__ = ["McapRecorder", "describe_os_error", "folder_problem", "recording_path", "write_all"]
