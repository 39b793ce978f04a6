"""Where the station's messages go: encoded once, onto the bus, into the recording, to in-process taps."""
from __future__ import annotations

import time
from typing import Any, Callable, Protocol

from groundstation.bus import messages as msg
from groundstation.bus.session import Bus


class Recording(Protocol):
    """What the outbox needs of a recorder (recording.recorder.McapRecorder, or the telemetry
    process that records for the station: app/telemetry_process.py)."""

    def write(self, key: str, payload: bytes, log_time_ns: int | None = None) -> None: ...

    def write_many(self, keys: list[str], payloads: list[bytes], log_time_ns: int | None = None) -> None: ...


class Outbox:
    """Encode each message once; send it on the bus and into the recording."""

    def __init__(self, bus: Bus | None, clock_now: Callable[[], float], epoch_ns: int | None = None) -> None:
        self.bus = bus
        self.recorder: Recording | None = None
        self._now = clock_now
        self._epoch_ns = time.time_ns() - int(clock_now() * 1e9) if epoch_ns is None else epoch_ns  # station time 0
        self.count = 0
        self.taps: list[Callable[[str, bytes], None]] = []  # in-process listeners (console, foxglove)
        self.before_bus: Callable[[], None] = lambda: None  # the loop lowers its priority here

    @property
    def epoch_s(self) -> float:
        """Unix time (s) of station time 0."""
        return self._epoch_ns / 1e9

    @property
    def epoch_ns(self) -> int:
        return self._epoch_ns

    def log_time_ns(self) -> int:
        return self._epoch_ns + int(self._now() * 1e9)

    def __call__(self, key: str, message: Any) -> None:
        payload = msg.encode(message)
        self.put_bytes(key, payload)

    def put_bytes(self, key: str, payload: bytes) -> None:
        self.count += 1
        if self.bus is not None:
            self.bus.put_bytes(key, payload)
        rec = self.recorder
        if rec is not None:
            rec.write(key, payload, self.log_time_ns())
        for tap in self.taps:
            tap(key, payload)

    def put_many(self, keys: list[str], payloads: list[bytes]) -> None:
        """A tick's messages: the same as `put_bytes` of each, with one recorder call. The bus
        comes last, so zenoh sends them while the loop sleeps rather than behind its other work."""
        self.count += len(keys)
        rec = self.recorder
        if rec is not None:
            rec.write_many(keys, payloads, self.log_time_ns())
        for tap in self.taps:
            for k, p in zip(keys, payloads):
                tap(k, p)
        if self.bus is not None:
            self.before_bus()
            put = self.bus.put_bytes
            for k, p in zip(keys, payloads):
                put(k, p)
