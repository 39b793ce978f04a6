"""MCAP recording of bus traffic: one file per run, chunked, JSON with JSON Schemas.

Channels are the bus keys; each channel's schema is the JSON Schema of the key's message
type (`groundstation.keys.Keys.message_type`), so Foxglove and `mcap` tools read the file
as is. The writer is flushed (current chunk closed and written) every `flush_interval`
seconds of wall time, so a killed process loses at most that much.
"""
from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import BinaryIO

from mcap.writer import CompressionType, Writer

from . import messages
from .keys import Keys


class McapRecorder:
    """Thread-safe MCAP writer keyed by bus topic. `write(key, payload, t_ns)`."""

    def __init__(self, path: str | Path, keys: Keys, flush_interval: float = 0.5,
                 foxglove_offset: float | None = None, foxglove_pose_rate: float = 10.0) -> None:
        """`foxglove_offset` (s, station time -> Unix time): also write the Foxglove-schema view
        of each message (`groundstation.foxglove_schemas`), poses at most `foxglove_pose_rate` Hz
        per drone, so a recording shows in Foxglove as the live view does. None: off."""
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: BinaryIO = open(self.path, "wb")
        self._writer = Writer(self._file, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="groundstation")
        self._keys = keys
        self._schemas: dict[type | None, int] = {}
        self._channels: dict[str, int] = {}
        self._lock = threading.Lock()
        self._flush_interval = flush_interval
        self._last_flush = time.monotonic()
        self._seq = 0
        self.count = 0
        self._closed = False
        self._fox_offset = foxglove_offset
        self._fox_period = 1.0 / foxglove_pose_rate
        self._fox_last: dict[str, float] = {}
        self._fox_schemas: dict[str, int] = {}

    def _channel(self, key: str) -> int:
        ch = self._channels.get(key)
        if ch is not None:
            return ch
        tp = self._keys.message_type(key)
        sid = self._schemas.get(tp)
        if sid is None:
            if tp is None:
                sid = 0  # schemaless channel: raw JSON
            else:
                sid = self._writer.register_schema(
                    name=messages.type_name(tp), encoding="jsonschema",
                    data=json.dumps(messages.json_schema(tp)).encode())
            self._schemas[tp] = sid
        ch = self._writer.register_channel(topic=key, message_encoding="json", schema_id=sid)
        self._channels[key] = ch
        return ch

    def write(self, key: str, payload: bytes, log_time_ns: int | None = None) -> None:
        now = time.monotonic()
        t_ns = time.time_ns() if log_time_ns is None else log_time_ns
        with self._lock:
            if self._closed:
                return
            ch = self._channel(key)
            self._seq += 1
            self._writer.add_message(channel_id=ch, log_time=t_ns, data=payload, publish_time=t_ns, sequence=self._seq)
            self.count += 1
            if self._fox_offset is not None:
                self._write_foxglove(key, payload, t_ns)
            if now - self._last_flush >= self._flush_interval:
                self._flush_locked(now)

    def _write_foxglove(self, key: str, payload: bytes, t_ns: int) -> None:
        tail = key.rsplit("/", 1)[-1]
        if tail in ("state", "setpoint") or key.endswith("/cmd") or key.endswith("/reply"):
            return  # plottable as they are: Foxglove reads the raw channel
        if tail == "pose":
            t = t_ns / 1e9
            if t - self._fox_last.get(key, -1e18) < self._fox_period:
                return
            self._fox_last[key] = t
        from .foxglove_schemas import translate

        try:
            derived = translate(key, payload, self._fox_offset)
        except Exception:  # a view that cannot be drawn must never cost the raw recording
            return
        for topic, schema_name, schema, data in derived:
            ch = self._channels.get(topic)
            if ch is None:
                sid = self._fox_schemas.get(schema_name)
                if sid is None:
                    sid = self._writer.register_schema(name=schema_name, encoding="jsonschema",
                                                       data=json.dumps(schema).encode())
                    self._fox_schemas[schema_name] = sid
                ch = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
                self._channels[topic] = ch
            self._seq += 1
            self._writer.add_message(channel_id=ch, log_time=t_ns, data=data, publish_time=t_ns, sequence=self._seq)

    def flush(self) -> None:
        with self._lock:
            if not self._closed:
                self._flush_locked(time.monotonic())

    def _flush_locked(self, now: float) -> None:
        self._writer.flush()
        self._last_flush = now

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._writer.finish()
            self._file.close()


class PeriodicFlusher:
    """Flushes a recorder on a timer even when no message arrives (quiet buses)."""

    def __init__(self, recorder: McapRecorder, interval: float) -> None:
        self._recorder = recorder
        self._interval = interval
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mcap-flush", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self._interval):
            self._recorder.flush()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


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
