"""What the console forwards to each browser: throttled live state plus a bounded ring of events.

The bus callback (a zenoh thread) calls `Relay.feed(key, payload)`: it never blocks, never
parses JSON, and takes no lock shared with the web server. Per-tick topics (pose, state)
keep only their latest payload with a sequence number; each browser's sender picks up
what changed since its last send at `rate` Hz (so <= 20 Hz per drone per topic per
browser however fast the station ticks). Everything else (paths, events, coverage,
regions, arena, alerts, clock) goes into each client's ring (`deque(maxlen)`), which drops
the oldest entries when a browser is slow. A new browser first gets the last minute of
every drone's state (one sample every `HISTORY_PERIOD` s: the plots start full), the latest
value of every sticky key (so the map fills at once), the recent alerts and the latest
recording alert (the recording state), then the live values.
"""
from __future__ import annotations

import itertools
import threading
import time
from collections import deque

THROTTLED = ("pose", "state")  # per-tick drone topics
DROPPED = ("setpoint", "cmd", "reply")  # never forwarded: high-rate or command echoes
ALERT_HISTORY = 50
HISTORY = 60.0  # s of state history a new browser gets
HISTORY_PERIOD = 0.5  # s between two kept states of a drone
RECORDING_ALERT = b'"kind":"recording_'  # recording_started / recording_stopped / recording_failed


class ClientQueue:
    """One browser's pending output: sequence numbers already sent, and a ring of events."""

    def __init__(self, ring_size: int) -> None:
        self.sent: dict[str, int] = {}
        self.ring: deque[tuple[str, bytes]] = deque(maxlen=ring_size)
        self.snapshot: list[tuple[str, bytes]] = []
        self.dropped = 0

    def push(self, key: str, payload: bytes) -> None:
        if len(self.ring) == self.ring.maxlen:
            self.dropped += 1
        self.ring.append((key, payload))


class Relay:
    """Fan-out of bus messages to browser clients (see module docstring)."""

    def __init__(self, prefix: str, ring_size: int = 2000) -> None:
        self.prefix = prefix
        self._plen = len(prefix.split("/"))
        self.ring_size = ring_size
        self.latest: dict[str, tuple[int, bytes]] = {}  # throttled key -> (seq, payload)
        self.sticky: dict[str, bytes] = {}  # key -> latest payload (paths, events, regions, ...)
        self.alerts: deque[tuple[str, bytes]] = deque(maxlen=ALERT_HISTORY)
        self.history: dict[str, deque[bytes]] = {}  # state key -> its last minute, one per HISTORY_PERIOD
        self._history_due: dict[str, float] = {}
        self.recording: bytes | None = None  # the latest recording alert
        self.clients: set[ClientQueue] = set()
        self._seq = itertools.count(1)
        self._clients_lock = threading.Lock()  # only guards add/remove against iteration copies
        self._clients_view: tuple[ClientQueue, ...] = ()
        self.received = 0

    def kind(self, key: str) -> str:
        """'throttled', 'dropped', 'alert' or 'sticky' for a key of the key space."""
        parts = key.split("/")[self._plen:]
        if len(parts) >= 3 and parts[0] == "drone":
            if len(parts) == 3 and parts[2] in THROTTLED:
                return "throttled"
            if parts[2] in DROPPED or len(parts) > 3:
                return "dropped"
            return "sticky"
        if parts[-1:] == ["reply"] or parts[-1:] == ["cmd"] or parts == ["events", "new"]:
            return "dropped"
        if parts == ["alerts"]:
            return "alert"
        return "sticky"

    def feed(self, key: str, payload: bytes) -> None:
        """Called from the bus thread for every sample; O(clients), no blocking."""
        self.received += 1
        k = self.kind(key)
        if k == "throttled":
            self.latest[key] = (next(self._seq), payload)
            if key.endswith("/state"):
                now = time.monotonic()
                if now >= self._history_due.get(key, 0.0):
                    self._history_due[key] = now + HISTORY_PERIOD
                    h = self.history.get(key)
                    if h is None:
                        h = self.history[key] = deque(maxlen=int(HISTORY / HISTORY_PERIOD))
                    h.append(payload)
            return
        if k == "dropped":
            return
        if k == "alert":
            self.alerts.append((key, payload))
            if RECORDING_ALERT in payload:
                self.recording = payload
        else:
            self.sticky[key] = payload
        for c in self._clients_view:
            c.push(key, payload)

    def add_client(self) -> ClientQueue:
        c = ClientQueue(self.ring_size)
        history = [(key, p) for key, h in list(self.history.items()) for p in list(h)]
        recording = [(f"{self.prefix}/alerts/recording", self.recording)] if self.recording is not None else []
        # the first state is never cut by the ring; history first, so plots get it in time order
        c.snapshot = history + list(self.sticky.items()) + list(self.alerts) + recording
        with self._clients_lock:
            self.clients.add(c)
            self._clients_view = tuple(self.clients)
        return c

    def remove_client(self, c: ClientQueue) -> None:
        with self._clients_lock:
            self.clients.discard(c)
            self._clients_view = tuple(self.clients)

    def collect(self, c: ClientQueue, max_items: int = 5000) -> list[tuple[str, bytes]]:
        """What to send to `c` now: its snapshot (once), changed throttled keys, then its ring (oldest first)."""
        out: list[tuple[str, bytes]] = []
        if c.snapshot:
            out.extend(c.snapshot)
            c.snapshot = []
        for key, (seq, payload) in list(self.latest.items()):
            if c.sent.get(key, 0) < seq:
                c.sent[key] = seq
                out.append((key, payload))
        ring = c.ring
        while ring and len(out) < max_items:
            out.append(ring.popleft())
        return out


def frame(items: list[tuple[str, bytes]]) -> str:
    """One WebSocket text frame: a JSON array of {"k": key, "m": message} without re-encoding."""
    return "[" + ",".join('{"k":"' + k + '","m":' + p.decode("utf-8", "replace") + "}" for k, p in items) + "]"
