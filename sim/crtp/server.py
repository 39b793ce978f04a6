"""Several simulated Crazyflies on cflib's UDP link, one UDP port each, in one thread.

`CrtpServer(world, ports)` binds one UDP socket per drone on loopback (cflib URI
`udp://127.0.0.1:PORT`: one datagram per CRTP packet, as cflib's `udpdriver` defines),
advances `world` in real time at `tick_rate`, and streams each drone's log blocks at their
periods. Everything runs in one thread (a selector loop), so the world is never touched
concurrently by the server; others reading the world take `server.lock`.

An optional `broadcast_port` models the radio's broadcast address: a datagram sent there
reaches every drone of the server (no reply), which is how packed external poses
(`EXT_POSE_PACKED`) and group commands of the high-level commander reach several
Crazyflies with one packet.

Each link is paced like a radio: every packet exchange (a request and its acknowledgement,
which carries at most one packet back) takes one slot of 1/`link_rate` s, and log packets
take slots too. Requests that arrive faster wait in the link's queue (as in cflib's radio
out-queue) instead of being answered in one burst, so a client is never flooded with more
replies than a radio could carry and loses none (cflib's 500-echo bandwidth check).
"""
from __future__ import annotations

import collections
import logging
import selectors
import socket
import threading
import time

import numpy as np

from sim.crtp.firmware import LOGS, LogInputs, SimFirmware
from sim.crtp.protocol import LOC_EXT_POSE_PACKED, PORT_LOCALIZATION, iter_pose_packed

log = logging.getLogger(__name__)


def free_udp_ports(count: int, host: str = "127.0.0.1") -> list[int]:
    """`count` distinct UDP ports free right now on `host` (for tests and `sitl --port 0`)."""
    socks, ports = [], []
    try:
        for _ in range(count):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((host, 0))
            socks.append(s)
            ports.append(s.getsockname()[1])
    finally:
        for s in socks:
            s.close()
    return ports


class CrtpServer:
    """Serve drones 0..len(ports)-1 of `world` over UDP CRTP links."""

    def __init__(self, world, ports: list[int], host: str = "127.0.0.1", tick_rate: float = 100.0,
                 address_ids: list[int] | None = None, broadcast_port: int | None = None,
                 clock=time.monotonic, link_rate: float = 1000.0, auto_arming: bool = True) -> None:
        self.world = world
        self.host = host
        self.ports = list(ports)
        self.tick = 1.0 / tick_rate
        ids = address_ids if address_ids is not None else [(k + 1) & 0xFF for k in range(len(ports))]
        self.firmware = [SimFirmware(world, k, ids[k], auto_arming=auto_arming) for k in range(len(ports))]
        self.slot = 1.0 / link_rate  # one packet exchange per slot and link (assumed ~1000/s, Crazyradio 2M)
        self._queues: list[collections.deque] = [collections.deque() for _ in ports]
        self._next_slot = [0.0] * len(ports)
        self._by_id: dict[int, list[int]] = {}
        for k, fw in enumerate(self.firmware):
            self._by_id.setdefault(fw.address_id, []).append(k)
        self.lock = threading.RLock()
        self._clock = clock
        self._sel = selectors.DefaultSelector()
        self._socks: list[socket.socket | None] = []
        self._peers: list[tuple | None] = [None] * len(ports)
        self._alive = [True] * len(ports)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._t0 = 0.0
        self._sim_t0 = float(getattr(world, "t", 0.0))
        for k, port in enumerate(self.ports):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            s.bind((host, port))
            s.setblocking(False)
            self.ports[k] = s.getsockname()[1]
            self._socks.append(s)
            self._sel.register(s, selectors.EVENT_READ, k)
        self._bsock: socket.socket | None = None
        if broadcast_port is not None:
            b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            b.bind((host, broadcast_port))
            b.setblocking(False)
            self.broadcast_port = b.getsockname()[1]
            self._bsock = b
            self._sel.register(b, selectors.EVENT_READ, -1)

    @property
    def uris(self) -> list[str]:
        return [f"udp://{self.host}:{port}" for port in self.ports]

    @property
    def broadcast_uri(self) -> str | None:
        return f"udp://{self.host}:{self.broadcast_port}" if self._bsock else None

    def sim_time(self) -> float:
        return self._sim_t0 + (self._clock() - self._t0)

    # ---- lifecycle --------------------------------------------------------------------
    def start(self) -> "CrtpServer":
        self._t0 = self._clock()
        self._thread = threading.Thread(target=self._run, name="crtp-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for s in [*self._socks, self._bsock]:
            if s is not None:
                s.close()
        self._sel.close()

    def kill(self, k: int) -> None:
        """Drone k's radio dies: its port closes and it answers nothing (the physics go on,
        so the onboard setpoint watchdog levels it out and then cuts the motors)."""
        with self.lock:
            self._alive[k] = False
            self._queues[k].clear()
            s = self._socks[k]
            if s is not None:
                self._sel.unregister(s)
                s.close()
                self._socks[k] = None

    def __enter__(self) -> "CrtpServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def counts(self) -> np.ndarray:
        """(n, 3) packets received so far per drone: setpoints, poses, everything else."""
        return np.array([[f.counters.setpoint, f.counters.pose,
                          sum(f.counters.by_port.values()) - f.counters.setpoint - f.counters.pose]
                         for f in self.firmware], dtype=float)

    # ---- loop -------------------------------------------------------------------------
    def _state_rows(self) -> list[LogInputs]:
        """Log-variable inputs per drone from the world: the onboard estimate where the world
        models one (`estimates`), else the truth; attitude from `euler` (rad) if present."""
        w = self.world
        pos = np.asarray(getattr(w, "estimates", None) if hasattr(w, "estimates") else w.positions, dtype=float)
        vel = np.asarray(w.velocities, dtype=float)
        euler = getattr(w, "euler", None) if hasattr(w, "euler") else None
        att = np.degrees(np.asarray(euler, dtype=float)) if euler is not None else np.zeros((len(pos), 3))
        att[:, 2] = np.degrees(np.asarray(w.yaws, dtype=float))
        vbat = np.asarray(w.battery_v, dtype=float)
        rows: list[LogInputs] = []
        for k in range(len(self.firmware)):
            rows.append({"x": pos[k, 0], "y": pos[k, 1], "z": pos[k, 2], "vx": vel[k, 0], "vy": vel[k, 1],
                         "vz": vel[k, 2], "roll": att[k, 0], "pitch": att[k, 1], "yaw": att[k, 2],
                         "vbat": vbat[k], "onboard": w.onboard_state(k)})
        return rows

    def _up(self, k: int) -> bool:
        """Drone k answers: not killed, and the world's radio faults (link_loss) allow it."""
        link_up = getattr(self.world, "link_up", None)
        return self._alive[k] and (link_up is None or bool(link_up(k)))

    def _send(self, k: int, datagrams: list[bytes]) -> None:
        s, peer = self._socks[k], self._peers[k]
        if s is None or peer is None:
            return
        for d in datagrams:
            try:
                s.sendto(d, peer)
            except OSError:
                pass

    def _broadcast(self, data: bytes, now: float) -> None:
        """A datagram on the broadcast address reaches every drone; packed poses are split
        here once and each item goes to the drone whose address id it names."""
        header, payload = data[0] if data else 0, data[1:]
        if header >> 4 == PORT_LOCALIZATION and header & 3 == 1 and payload[:1] == bytes((LOC_EXT_POSE_PACKED,)):
            for ident, x, y, z, comp in iter_pose_packed(payload):
                for k in self._by_id.get(ident, ()):
                    if self._up(k):
                        self.firmware[k].packed_pose(now, x, y, z, comp)
            return
        for k, f in enumerate(self.firmware):
            if self._up(k):
                f.handle(data, now)

    def _receive(self, k: int, now: float) -> None:
        sock = self._bsock if k < 0 else self._socks[k]
        assert sock is not None  # only sockets still open reach here (`_run` drops killed ones)
        for _ in range(256):
            try:
                data, peer = sock.recvfrom(64)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if k < 0:
                self._broadcast(data, now)
                continue
            self._peers[k] = peer
            self._queues[k].append(data)

    def _serve_queues(self) -> float:
        """Answer queued requests, one per free slot of each link; returns the clock time of
        the next slot a waiting request needs (inf if none waits)."""
        wake = float("inf")
        t = self._clock()
        for k, q in enumerate(self._queues):
            if not q:
                continue
            now = self.sim_time()
            while q and self._next_slot[k] <= t:
                data = q.popleft()
                self._next_slot[k] = max(self._next_slot[k], t - self.slot) + self.slot
                replies = self.firmware[k].handle(data, now)
                if self._up(k):
                    self._send(k, replies)
            if q:
                wake = min(wake, self._next_slot[k])
        return wake

    def _take_slots(self, k: int, n: int) -> None:
        """Log packets ride acknowledgements: they use link slots as replies do."""
        t = self._clock()
        self._next_slot[k] = max(self._next_slot[k], t - self.slot) + n * self.slot

    def _run(self) -> None:
        next_tick = self._clock()
        rows: list | None = None
        wake = float("inf")
        while not self._stop.is_set():
            timeout = max(0.0, min(next_tick, wake) - self._clock())
            if self._sel.get_map():
                events = self._sel.select(timeout)
            else:
                time.sleep(timeout)
                events = []
            with self.lock:
                now = self.sim_time()
                for key, _ in events:
                    sock = key.fileobj
                    if isinstance(sock, socket.socket) and sock.fileno() >= 0:  # not closed (killed) since the select
                        self._receive(key.data, now)
                wake = self._serve_queues()
                if self._clock() < next_tick:
                    continue
                next_tick += self.tick
                if self._clock() > next_tick + 10 * self.tick:  # fell far behind: do not spiral
                    next_tick = self._clock() + self.tick
                try:
                    self.world.advance(now)
                except Exception:  # the physics must not kill the link layer silently
                    log.exception("world.advance failed")
                    raise
                rows = None
                for k, fw in enumerate(self.firmware):
                    if not self._up(k):
                        continue
                    fw.tick(now)

                    def row(k=k, fw=fw, now=now):
                        nonlocal rows
                        if rows is None:
                            rows = self._state_rows()
                        return fw.log_row(now, rows[k])

                    logs = fw.due_logs(now, row)
                    if logs:
                        self._take_slots(k, len(logs))
                        self._send(k, logs)


__all__ = ["CrtpServer", "free_udp_ports", "LOGS"]
