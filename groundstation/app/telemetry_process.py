"""The station's telemetry process: the tick's telemetry encoded, recorded and published off the loop.

A station paced by the wall clock starts `python -m groundstation.app.telemetry_process` and
gives it, through a pipe, each tick's `TickSnapshot` in its wire form (loop/telemetry.py), the
station's other messages for the recording, and recording start / stop. The process runs the
same `TelemetryPublisher` as a lockstep station runs inline, with its own interpreter (no GIL
shared with the loop), its own Zenoh session and the recorder (recording/recorder.py). The
loop thread's part is a few array copies and one non-blocking `os.write` per tick: a busy
machine, a slow disk or a full bus can delay the telemetry, never a setpoint.

The process is a second Zenoh peer of the station: it connects to the station's session and
listens on the station's listen addresses with a port the OS picks, so subscribers connected
to the station reach it through Zenoh's gossip (a firewall must let that port through, or set
`[station] telemetry = "inline"`). In client mode it connects to the same router.

Frames both ways: 4-byte little-endian length, 1-byte kind, body. To the process: `I` init
(pickled dict), `T` a snapshot, `M` (key, payload, log time ns) to record, `B` (keys, payloads,
log time ns) to record, `C` a control tuple
("record", ...), ("stop_record",), ("stats",), ("close",). Back: pickled event tuples ("ready",),
("recording", path, error), ("recording_failed", reason), ("stopped", path, failed),
("stats", stats) for ("stats",), ("closed", stats). If the process dies, the station alerts and publishes inline from then on.
"""
from __future__ import annotations

import dataclasses
import fcntl
import logging
import os
import pickle
import re
import select
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable

log = logging.getLogger(__name__)

_FRAME = struct.Struct("<IB")
PIPE_SIZE = 1 << 20  # bytes of pipe buffer (~100 ticks of 50 drones)
F_SETPIPE_SZ = 1031  # fcntl command (Linux)
START_TIMEOUT = 30.0  # s for the process to import, open its session and reach the station's
LAG_TICKS = 100  # snapshots queued beyond the pipe: the process cannot keep up (an alert, once per episode)
# the process's nice value: where it shares a core with the loop (a CPU hog on the other one) the loop
# weighs ten times more and takes the core back sooner (50 drones beside a hog, 60 s: 195 -> 19 missed
# deadlines, tick p99 8.5 -> 4.4 ms); on an idle core it still gets every cycle it wants
TELEMETRY_NICE = 10
Event = tuple


def _frame(kind: bytes, body: bytes) -> bytes:
    return _FRAME.pack(len(body), kind[0]) + body


def mirror_endpoints(listen: list[str]) -> tuple[list[str], list[str]]:
    """(where the process connects to reach the station, where it listens itself) for a station
    listening on `listen`: the same addresses, loopback for wildcards, and an OS-chosen port."""
    connect, own = [], []
    for ep in listen:
        if ep.startswith("unixsock-stream/"):
            connect.append(ep)
            own.append(f"{ep}.telemetry-{os.getpid()}")
            continue
        m = re.match(r"^([a-z]+)/(\[[^\]]+\]|[^:/]+):(\d+)(.*)$", ep)
        if not m:
            continue
        proto, host, port, rest = m.groups()
        if port != "0":
            local = {"0.0.0.0": "127.0.0.1", "[::]": "[::1]"}.get(host, host)
            connect.append(f"{proto}/{local}:{port}{rest}")
        own.append(f"{proto}/{host}:0{rest}")
    return connect, own


class TelemetryProcess:
    """The station side: same surface as `TelemetryPublisher` (`submit`, `close`, `published`),
    and a recorder's (`write`, `write_many`) for the station's other messages."""

    def __init__(self, init: dict[str, Any], fallback: Callable[[Any], None],
                 on_event: Callable[[Event], None]) -> None:
        """`init`: what the process needs (see `_Worker`); `fallback(snapshot)` publishes inline
        if the process dies; `on_event(event)` gets its events (in the loop thread, from `poll`)."""
        self._fallback = fallback
        self._on_event = on_event
        self.proc = subprocess.Popen([sys.executable, "-m", "groundstation.app.telemetry_process"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, close_fds=True)
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self._w, self._r = self.proc.stdin.fileno(), self.proc.stdout.fileno()
        for fd in (self._w, self._r):
            try:
                fcntl.fcntl(fd, F_SETPIPE_SZ, PIPE_SIZE)
            except OSError:  # not Linux, or above /proc/sys/fs/pipe-max-size: the default buffer
                pass
            os.set_blocking(fd, False)
        self._out = bytearray()
        self._lagging = False
        self._lock = threading.Lock()
        self._in = bytearray()
        self._events: list[Event] = []
        self.dead: str | None = None  # why the process is gone (None while it runs)
        self.submitted = 0
        self.published = 0  # snapshots the process published (known once it closed)
        self.messages = 0
        self.stats: dict[str, Any] = {}
        self._send(b"I", pickle.dumps(init))
        ready = self._wait("ready", START_TIMEOUT)
        if ready is None:
            self.proc.kill()
            raise RuntimeError(f"the telemetry process did not start within {START_TIMEOUT:g} s "
                               f"({self.dead or 'no answer'})")

    # ---- to the process ----------------------------------------------------------------------
    def submit(self, snapshot: Any) -> None:
        """One tick's snapshot (loop thread): queued for the process without waiting."""
        self.submitted += 1
        if self.dead is None:
            data = snapshot.to_bytes()
            self._send(b"T", data)
            behind = len(self._out) // max(len(data), 1)  # snapshots the pipe could not take yet
            if behind >= LAG_TICKS and not self._lagging:
                self._lagging = True
                self._events.append(("lagging", behind))
            elif behind == 0:
                self._lagging = False
        if self.dead is not None:
            self._fallback(snapshot)
        if self._events or self._readable():
            self.poll()

    def write(self, key: str, payload: bytes, log_time_ns: int | None = None) -> None:
        """A message of the station's own (alert, path, command) for the recording."""
        if self.dead is None:
            self._send(b"M", pickle.dumps((key, payload, log_time_ns)))

    def write_many(self, keys: list[str], payloads: list[bytes], log_time_ns: int | None = None) -> None:
        """Messages for the recording in one frame (one write, one wake-up of the process)."""
        if self.dead is None:
            self._send(b"B", pickle.dumps((keys, payloads, log_time_ns)))

    def start_recording(self, path: Path, flush_interval: float, foxglove_offset: float | None,
                        keys: list[str], timeout: float = 10.0) -> str | None:
        """Open a recording in the process; None, or why it could not."""
        self._send(b"C", pickle.dumps(("record", str(path), flush_interval, foxglove_offset, keys)))
        ev = self._wait("recording", timeout)
        if ev is None:
            return self.dead or f"the telemetry process did not open the recording within {timeout:g} s"
        return ev[2]

    def stop_recording(self, timeout: float = 30.0) -> str | None:
        """Close the recording after every snapshot sent so far; its failure reason, if it failed."""
        if self.dead is not None:
            return self.dead
        self._send(b"C", pickle.dumps(("stop_record",)))
        ev = self._wait("stopped", timeout)
        return self.dead if ev is None else ev[2]

    def counts(self, timeout: float = 10.0) -> dict[str, Any]:
        """The process's `stats` once everything sent so far is published ({} if it does not answer)."""
        if self.dead is not None:
            return {}
        self._send(b"C", pickle.dumps(("stats",)))
        ev = self._wait("stats", timeout)
        return {} if ev is None else ev[1]

    def close(self, timeout: float = 30.0) -> None:
        """Publish and record everything sent so far, then end the process."""
        if self.dead is None:
            self._send(b"C", pickle.dumps(("close",)))
            ev = self._wait("closed", timeout)
            if ev is not None:
                self.stats = ev[1]
                self.published, self.messages = self.stats.get("published", 0), self.stats.get("messages", 0)
        try:
            self.proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        if self.dead is None:
            self.dead = "closed"

    def _send(self, kind: bytes, body: bytes) -> None:
        with self._lock:  # the loop's snapshots, and other threads' messages for the recording
            self._out += _frame(kind, body)
            self._flush_locked()

    def _flush_out(self) -> None:
        with self._lock:
            self._flush_locked()

    def _flush_locked(self) -> None:
        while self._out and self.dead is None:
            try:
                n = os.write(self._w, self._out)
            except BlockingIOError:
                return  # the pipe is full: the rest goes with the next tick's write
            except (BrokenPipeError, OSError) as exc:
                self._died(f"its pipe broke ({exc.__class__.__name__})")
                return
            del self._out[:n]

    # ---- from the process --------------------------------------------------------------------
    def _readable(self) -> bool:
        return bool(select.select([self._r], [], [], 0)[0])

    def poll(self) -> None:
        """Hand the process's events to `on_event` (loop thread); notice a dead process."""
        self._read()
        events, self._events = self._events, []
        for ev in events:
            self._on_event(ev)
        if self.dead is None and self.proc.poll() is not None:
            self._died(f"it exited with code {self.proc.returncode}")

    def _read(self) -> None:
        while True:
            try:
                data = os.read(self._r, 1 << 16)
            except BlockingIOError:
                break
            except OSError:
                data = b""
            if not data:
                if self.dead is None and self.proc.poll() is not None:
                    self._died(f"it exited with code {self.proc.returncode}")
                break
            self._in += data
        while len(self._in) >= _FRAME.size:
            n, _ = _FRAME.unpack_from(self._in)
            if len(self._in) < _FRAME.size + n:
                break
            body = bytes(self._in[_FRAME.size:_FRAME.size + n])
            del self._in[:_FRAME.size + n]
            self._events.append(pickle.loads(body))

    def _wait(self, kind: str, timeout: float) -> Event | None:
        """Wait (flushing what is queued) for the process's next event of `kind`; the others
        stay queued for `poll`."""
        end = time.monotonic() + timeout
        while self.dead is None:
            for k, ev in enumerate(self._events):
                if ev[0] == kind:
                    del self._events[k]
                    return ev
            self._flush_out()
            left = end - time.monotonic()
            if left <= 0:
                return None
            select.select([self._r], [self._w] if self._out else [], [], min(left, 0.05))
            self._read()
            if self.proc.poll() is not None and not self._readable():
                self._read()
                if not any(ev[0] == kind for ev in self._events):
                    self._died(f"it exited with code {self.proc.returncode}")
        return None

    def _died(self, why: str) -> None:
        self.dead = f"the telemetry process stopped: {why}"
        log.error("%s", self.dead)
        self._out.clear()
        self._events.append(("died", self.dead))


# ---- the process ---------------------------------------------------------------------------------
class _Worker:
    """The process side: frames from stdin, events to stdout."""

    def __init__(self, init: dict[str, Any], events_fd: int) -> None:
        from groundstation.app.outbox import Outbox
        from groundstation.bus.config import BusSection
        from groundstation.bus.session import Bus
        from groundstation.bus.tick_encoder import TickEncoder
        from groundstation.loop.telemetry import TelemetryPublisher

        self.events_fd = events_fd
        self.init = init
        self.t = 0.0
        bus: Bus | None = None
        section: BusSection | None = init.get("bus")
        if section is not None:
            if section.mode == "client":
                own = dataclasses.replace(section, listen=[])
            else:
                connect, listen = mirror_endpoints(section.listen)
                own = dataclasses.replace(section, listen=listen, connect=connect + list(section.connect))
            bus = Bus(own)
            bus.declare_publishers(init["tick_keys"])
        self.bus = bus
        self.outbox = Outbox(bus, lambda: self.t, epoch_ns=init["epoch_ns"])
        enc = TickEncoder(init["names"], init["uris"], init["bodies"])
        k = init["keys"]
        self.publisher = TelemetryPublisher(enc, self._publish, k["fleet"], k["pose"], k["state"], k["setpoint"],
                                            every=init["every"])
        self.recorder: Any = None
        self.topics: dict[str, int] = {}
        # a tick's key list (the publisher's lists repeat tick after tick) -> its publishers, its messages by topic
        self._batches: dict[tuple[str, ...], tuple[list[Any], list[tuple[str, int]]]] = {}
        if bus is not None and init.get("station_zid"):
            self._wait_for_station(init["station_zid"])

    def _wait_for_station(self, zid: str, timeout: float = 10.0) -> None:
        """Until this session is linked to the station's (its subscribers get our samples)."""
        assert self.bus is not None
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if zid in {str(z) for z in self.bus.session.info.peers_zid()} | {
                    str(z) for z in self.bus.session.info.routers_zid()}:
                return
            time.sleep(0.01)
        log.warning("telemetry process: not linked to the station's session after %g s", timeout)

    def emit(self, *event: Any) -> None:
        data = _frame(b"E", pickle.dumps(event))
        while data:
            n = os.write(self.events_fd, data)
            data = data[n:]

    def handle(self, kind: int, body: bytes) -> bool:
        """One frame; False after `close`."""
        from groundstation.loop.telemetry import TickSnapshot

        if kind == ord("T"):
            snap = TickSnapshot.from_bytes(body)
            self.t = snap.t
            self.publisher.submit(snap)
        elif kind == ord("M"):
            key, payload, t_ns = pickle.loads(body)
            if self.recorder is not None:
                self.recorder.write(key, payload, t_ns)
        elif kind == ord("B"):
            keys, payloads, t_ns = pickle.loads(body)
            if self.recorder is not None:
                self.recorder.write_many(keys, payloads, t_ns)
        elif kind == ord("C"):
            cmd = pickle.loads(body)
            if cmd[0] == "record":
                self._record(*cmd[1:])
            elif cmd[0] == "stop_record":
                self.emit("stopped", *self._stop_recording())
            elif cmd[0] == "stats":
                self.emit("stats", self.stats())
            elif cmd[0] == "close":
                self.finish()
                self.emit("closed", self.stats())
                return False
        return True

    def stats(self) -> dict[str, Any]:
        """Snapshots and messages published so far, and messages by topic (the key's last part)."""
        return {"published": self.publisher.published, "messages": self.publisher.messages, "topics": dict(self.topics)}

    def _publish(self, keys: list[str], payloads: list[bytes]) -> None:
        """A tick's messages: what `Outbox.put_many` does (recording, taps, then the bus), with the
        key list's publishers and per-topic counts looked up once per distinct list, not per message."""
        out = self.outbox
        batch = tuple(keys)
        known = self._batches.get(batch)
        if known is None:
            counts: dict[str, int] = {}
            for key in keys:
                topic = key.rsplit("/", 1)[-1]
                counts[topic] = counts.get(topic, 0) + 1
            pubs = self.bus.declare_publishers(keys) if self.bus is not None else []  # declared at start
            if len(self._batches) >= 16:
                self._batches.clear()
            known = self._batches[batch] = pubs, list(counts.items())
        pubs, by_topic = known
        out.count += len(keys)
        rec = out.recorder
        if rec is not None:
            rec.write_many(keys, payloads, out.log_time_ns())
        topics = self.topics
        for topic, n in by_topic:
            topics[topic] = topics.get(topic, 0) + n
        for tap in out.taps:
            for k, p in zip(keys, payloads):
                tap(k, p)
        if self.bus is not None:
            out.before_bus()
            for pub, p in zip(pubs, payloads):
                pub.put(p)

    def _record(self, path: str, flush_interval: float, foxglove_offset: float | None, keys: list[str]) -> None:
        from groundstation.interop.foxglove_schemas import translate
        from groundstation.recording.recorder import McapRecorder, describe_os_error

        if self.recorder is not None:
            self.emit("recording", str(self.recorder.path), None)
            return
        try:
            rec = McapRecorder(path, self._keys(), flush_interval, foxglove_offset=foxglove_offset, view=translate,
                               on_error=lambda reason: self._failed(reason))
        except OSError as exc:
            self.emit("recording", path, f"cannot write a recording there ({describe_os_error(exc)})")
            return
        rec.prepare(keys)
        self.recorder = self.outbox.recorder = rec
        self.emit("recording", path, None)

    def _keys(self) -> Any:
        from groundstation.bus.keys import Keys

        return Keys(self.init["prefix"])

    def _failed(self, reason: str) -> None:
        """The recorder's writer thread after a write error: stop handing it messages, tell the station."""
        self.outbox.recorder = None
        self.recorder = None
        try:
            self.emit("recording_failed", reason)
        except OSError:
            pass

    def _stop_recording(self) -> tuple[str | None, str | None]:
        rec, self.recorder, self.outbox.recorder = self.recorder, None, None
        if rec is None:
            return None, None
        rec.close()
        return str(rec.path), rec.failed

    def finish(self) -> None:
        self._stop_recording()
        if self.bus is not None:
            self.bus.close()


def _read_exact(f: Any, n: int) -> bytes | None:
    data = f.read(n)
    return data if data is not None and len(data) == n else None


def main() -> int:
    from groundstation.loop.priority import background_process

    logging.basicConfig(level=logging.WARNING, format="telemetry process: %(levelname)s %(message)s")
    background_process(nice=TELEMETRY_NICE)  # a snapshot written to it must not take the loop's core from the loop
    src = os.fdopen(sys.stdin.fileno(), "rb", buffering=1 << 20)
    events_fd = sys.stdout.fileno()
    os.set_blocking(events_fd, True)
    head = _read_exact(src, _FRAME.size)
    if head is None:
        return 1
    n, kind = _FRAME.unpack(head)
    body = _read_exact(src, n)
    if kind != ord("I") or body is None:
        return 1
    worker = _Worker(pickle.loads(body), events_fd)
    worker.emit("ready")
    while True:
        head = _read_exact(src, _FRAME.size)
        if head is None:  # the station is gone (killed): finish the recording, then stop
            worker.finish()
            return 0
        n, kind = _FRAME.unpack(head)
        body = _read_exact(src, n)
        if body is None:
            worker.finish()
            return 0
        try:
            if not worker.handle(kind, body):
                return 0
        except Exception:  # one bad frame must not end the telemetry of the rest of the flight
            log.exception("frame %r not handled", chr(kind))


if __name__ == "__main__":
    sys.exit(main())
