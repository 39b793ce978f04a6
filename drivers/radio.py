"""Radio budget and packed external poses: how many Crazyflies fit on one Crazyradio.

A Crazyradio carries roughly 500 packets/s each way, shared by every Crazyflie on it
(cflib re-tunes the dongle per packet). Per drone the uplink carries setpoints, external
poses and cflib's 10 Hz latency ping; the downlink carries log packets, and every downlink
packet rides on the acknowledgement of an uplink packet, so a drone costs
max(uplink, downlink) radio transactions per second. Poses can instead be broadcast
packed, two drones per `EXT_POSE_PACKED` packet (firmware `crtp_localization_service.c`,
11-byte items after the type byte), which cflib defines but does not send; `PoseBroadcaster`
sends them through cflib's low-level radio (`RadioManager.open(...).send_packet`) to the
broadcast address, or to a simulated radio's broadcast port for `udp://` sims.

`RadioConfig` is the `[radio]` table of the station config.
"""
from __future__ import annotations

import logging
import math
import re
import socket
import threading
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np

from drivers.base import DriverConfigError, DriverError, Pose

PING_HZ = 10.0  # cflib link_statistics latency ping, started on every connection
BROADCAST_ADDRESS = (0xFF, 0xE7, 0xE7, 0xE7, 0xE7)  # Crazyflie nRF firmware broadcast pipe
LOC_PORT, LOC_GENERIC_CH = 6, 1
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RadioConfig:
    """`[radio]`: link options for the Crazyflie driver and the per-radio packet budget."""

    capacity: float = 500.0  # packets/s each way per Crazyradio
    setpoint_hz: float = 100.0  # the driver sends setpoints at most this often per drone
    pose_hz: float = 100.0  # external poses per drone per second (at most)
    log_period_ms: int = 20  # period of each of the driver's two log blocks
    pack_poses: bool = True  # broadcast poses two per EXT_POSE_PACKED packet
    sim_broadcast: str = ""  # udp://host:port of a simulated radio's broadcast port ("" = unicast poses)
    budget_udp: bool = False  # also budget udp:// links (sims) as if they shared one radio per host
    link_timeout: float = 0.5  # s without log data -> link reported lost
    reconnect_interval: float = 1.0  # s between reconnection attempts after a loss (0 = never)
    toc_cache: str = "~/.cache/groundstation/cflib-toc"  # cflib TOC cache folder ("" = none)
    estimator: int = 2  # stabilizer.estimator: 1 complementary, 2 Kalman (needed for extpose)
    controller: int = 1  # stabilizer.controller: 1 PID, 2 Mellinger, 3 INDI, 4 Brescianini, 5 Lee
    ext_pos_std: float = 0.0  # locSrv.extPosStdDev to set on connect (0 = firmware default 0.01 m)
    mode: Literal["position", "velocity", "attitude"] = "position"  # what the fleet loop streams

    def validate(self) -> None:
        if not 50.0 <= self.capacity <= 2000.0:
            raise ValueError(f"capacity: must be within 50..2000 packets/s, got {self.capacity}")
        for name in ("setpoint_hz", "pose_hz"):
            v = getattr(self, name)
            if not 1.0 <= v <= 500.0:
                raise ValueError(f"{name}: must be within 1..500 Hz, got {v}")
        if not 10 <= self.log_period_ms <= 2540:
            raise ValueError(f"log_period_ms: must be within 10..2540 (firmware limit), got {self.log_period_ms}")
        if not 0.1 <= self.link_timeout <= 10.0:
            raise ValueError(f"link_timeout: must be within 0.1..10 s, got {self.link_timeout}")
        if self.reconnect_interval < 0:
            raise ValueError("reconnect_interval: must be >= 0")
        if self.estimator not in (1, 2, 3):
            raise ValueError(f"estimator: must be 1 (complementary), 2 (Kalman) or 3 (UKF), got {self.estimator}")
        if self.controller not in (1, 2, 3, 4, 5):
            raise ValueError(f"controller: must be 1..5, got {self.controller}")
        if self.sim_broadcast and not re.match(r"^udp://[^:/]+:\d+$", self.sim_broadcast):
            raise ValueError(f"sim_broadcast: {self.sim_broadcast!r} must look like udp://127.0.0.1:19849")
        if self.ext_pos_std < 0:
            raise ValueError("ext_pos_std: must be >= 0")


@dataclass(frozen=True)
class RadioLoad:
    """Packets per second one radio must carry, by kind, against its capacity."""

    radio: str
    drones: list[str]
    setpoints: float
    poses: float
    pings: float
    logs: float
    polls: float  # extra uplink packets needed only to fetch downlink data
    capacity: float

    @property
    def uplink(self) -> float:
        return self.setpoints + self.poses + self.pings + self.polls

    @property
    def downlink(self) -> float:
        return self.logs + self.pings

    @property
    def overloaded(self) -> bool:
        return self.uplink > self.capacity or self.downlink > self.capacity

    def describe(self) -> str:
        return (f"radio {self.radio} ({len(self.drones)} drones: {', '.join(self.drones)}) needs "
                f"{self.uplink:.0f} packets/s up (setpoints {self.setpoints:.0f}, poses {self.poses:.0f}, "
                f"pings {self.pings:.0f}, polls for logs {self.polls:.0f}) and {self.downlink:.0f} down "
                f"(logs {self.logs:.0f}, pings {self.pings:.0f}); capacity {self.capacity:.0f} each way")


def radio_of(uri: str, budget_udp: bool = False) -> str | None:
    """The shared medium a link uses: `radio://N` for every URI on dongle N, `usb://N` for a
    cable, a udp host when `budget_udp`; None when the link is not budgeted."""
    m = re.match(r"^radio://([^/]+)", uri)
    if m:
        return f"radio://{m.group(1)}"
    m = re.match(r"^usb://(\d+)", uri)
    if m:
        return f"usb://{m.group(1)}"
    m = re.match(r"^udp://([^:/]+)", uri)
    if m and budget_udp:
        return f"udp://{m.group(1)}"
    return None


def log_packets_per_s(cfg: RadioConfig) -> float:
    """Downlink log packets per drone: the driver's two blocks at `log_period_ms`."""
    return 2 * 1000.0 / cfg.log_period_ms


def radio_loads(drones: list[tuple[str, str]], cfg: RadioConfig) -> list[RadioLoad]:
    """Load of every radio for `drones` = [(name, uri)], with poses packed if `cfg.pack_poses`."""
    groups: dict[str, list[str]] = {}
    for name, uri in drones:
        key = radio_of(uri, cfg.budget_udp)
        if key is not None:
            groups.setdefault(key, []).append(name)
    loads = []
    for key, names in groups.items():
        n = len(names)
        own_up = cfg.setpoint_hz + PING_HZ + (0.0 if cfg.pack_poses else cfg.pose_hz)
        down = log_packets_per_s(cfg) + PING_HZ
        poses = (math.ceil(n / 2) if cfg.pack_poses else n) * cfg.pose_hz
        capacity = math.inf if key.startswith("usb://") else cfg.capacity  # a cable is not shared
        loads.append(RadioLoad(key, names, n * cfg.setpoint_hz, poses, n * PING_HZ, n * log_packets_per_s(cfg),
                               n * max(0.0, down - own_up), capacity))
    return loads


def check_budget(drones: list[tuple[str, str]], cfg: RadioConfig, where: str = "config") -> list[RadioLoad]:
    """Raise DriverConfigError, with the numbers, if any radio is overloaded; else return the loads."""
    loads = radio_loads(drones, cfg)
    bad = [ld for ld in loads if ld.overloaded]
    if bad:
        hint = ("lower radio.setpoint_hz / radio.pose_hz, raise radio.log_period_ms, "
                + ("" if cfg.pack_poses else "set radio.pack_poses = true, ")
                + "or move drones to another Crazyradio")
        raise DriverConfigError(f"{where}: radio: " + "; ".join(ld.describe() for ld in bad) + f" -- {hint}")
    return loads


# ---- packed poses -----------------------------------------------------------------------

_MASK9 = (1 << 9) - 1


def compress_quaternions(q: np.ndarray) -> np.ndarray:
    """(n, 4) quaternions x, y, z, w -> (n,) uint32, firmware quatcompress.h ("smallest three")."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    n = len(q)
    big = np.argmax(np.abs(q), axis=1)
    negate = q[np.arange(n), big] < 0
    comp = big.astype(np.uint64)
    for i in range(4):
        use = big != i
        negbit = ((q[:, i] < 0) ^ negate).astype(np.uint64)
        mag = np.minimum(np.floor(_MASK9 * np.abs(q[:, i]) * math.sqrt(2.0) + 0.5), _MASK9).astype(np.uint64)
        comp = np.where(use, (comp << np.uint64(10)) | (negbit << np.uint64(9)) | mag, comp)
    return (comp & np.uint64(0xFFFFFFFF)).astype(np.uint32)


def pack_poses(ids: np.ndarray, positions: np.ndarray, quaternions: np.ndarray) -> list[bytes]:
    """CRTP payloads (localization generic channel) of EXT_POSE_PACKED, two drones each:
    type 9, then per drone id (uint8), x, y, z (int16 mm), compressed quaternion (uint32)."""
    ids = np.asarray(ids, dtype=int)
    mm = np.clip(np.round(np.asarray(positions, dtype=float) * 1000.0), -32768, 32767).astype("<i2")
    comp = compress_quaternions(quaternions)
    item = np.zeros(len(ids), dtype=np.dtype([("id", "u1"), ("x", "<i2"), ("y", "<i2"), ("z", "<i2"), ("q", "<u4")]))
    item["id"], item["x"], item["y"], item["z"], item["q"] = ids & 0xFF, mm[:, 0], mm[:, 1], mm[:, 2], comp
    raw = item.tobytes()
    return [b"\x09" + raw[k * 11:(k + 2) * 11] for k in range(0, len(ids), 2)]


class UdpBroadcast:
    """A simulated radio's broadcast port (`CrtpServer(broadcast_port=...)`): one datagram
    reaches every simulated Crazyflie on that radio."""

    def __init__(self, uri: str) -> None:
        m = re.match(r"^udp://([^:/]+):(\d+)$", uri)
        if not m:
            raise DriverConfigError(f"radio.sim_broadcast: {uri!r} must look like udp://127.0.0.1:19849")
        self._addr = (m.group(1), int(m.group(2)))
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)

    def send(self, port: int, channel: int, payload: bytes) -> None:
        try:
            self._sock.sendto(bytes((((port & 0xF) << 4) | 0x0C | channel,)) + payload, self._addr)
        except OSError:
            pass  # a full socket buffer drops the packet, as the air would

    def close(self) -> None:
        self._sock.close()


class CrazyradioBroadcast:
    """The Crazyradio's broadcast address through cflib's shared low-level radio instance;
    packets are not acknowledged (sent `retries + 1` times by the dongle)."""

    def __init__(self, devid: int, channel: int, datarate: str = "2M") -> None:
        from cflib.crtp.radiodriver import RadioManager
        from cflib.drivers.crazyradio import Crazyradio

        rates = {"250K": Crazyradio.DR_250KPS, "1M": Crazyradio.DR_1MPS, "2M": Crazyradio.DR_2MPS}
        self._radio = RadioManager.open(devid)
        self._radio.set_channel(channel)
        self._radio.set_data_rate(rates[datarate])
        self._radio.set_address(BROADCAST_ADDRESS)

    def send(self, port: int, channel: int, payload: bytes) -> None:
        self._radio.send_packet([((port & 0xF) << 4) | 0x0C | channel, *payload])

    def close(self) -> None:
        self._radio.close()


class PoseBroadcaster:
    """Send the mocap poses of several drones in packed packets: ceil(n/2) packets per frame.

    `ids` maps drone name -> firmware id (last byte of its radio address; for sims, the id
    the simulated radio gave it). `transport` is a `UdpBroadcast` or `CrazyradioBroadcast`.
    Drivers `submit` poses (never blocking); `flush` sends the new ones; `start(rate)` runs
    `flush` in a thread at `rate` Hz.
    """

    def __init__(self, ids: dict[str, int], transport) -> None:
        self.ids = dict(ids)
        self.transport = transport
        self.packets_sent = 0
        self._new: dict[str, Pose] = {}
        self._cond = threading.Condition()
        self._released: set[str] = set()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def submit(self, name: str, pose: Pose) -> None:
        with self._cond:
            self._new[name] = pose
            if len(self._new) >= len(self.ids):  # a complete frame: send it now
                self._cond.notify()

    def send(self, poses: dict[str, Pose]) -> int:
        """Send `poses` now, packed; returns the number of packets."""
        names = [n for n in self.ids if n in poses]
        if not names:
            return 0
        ids = np.array([self.ids[n] for n in names])
        pos = np.array([poses[n].position for n in names], dtype=float)
        quat = np.array([poses[n].quaternion for n in names], dtype=float)
        payloads = pack_poses(ids, pos, quat)
        for pl in payloads:
            self.transport.send(LOC_PORT, LOC_GENERIC_CH, pl)
        self.packets_sent += len(payloads)
        return len(payloads)

    def flush(self) -> int:
        with self._cond:
            new, self._new = self._new, {}
        return self.send(new)

    def start(self, rate: float) -> "PoseBroadcaster":
        """Send each complete frame as soon as every drone's pose is in, a partial one after
        1/rate s, and on average at most `rate` frames per second (newest pose wins)."""

        def loop() -> None:
            dt = 1.0 / rate
            allowed = -math.inf  # token bucket two frames deep: late frames catch up, the average stays capped
            while not self._stop.is_set():
                with self._cond:
                    if len(self._new) < len(self.ids):
                        self._cond.wait(dt)
                    wait = allowed - time.monotonic()
                if wait > 0:
                    self._stop.wait(wait)
                if self._stop.is_set():
                    return
                if self._new:
                    now = time.monotonic()
                    allowed = max(allowed + dt, now - 2 * dt)
                    try:
                        self.flush()
                    except Exception as exc:  # the radio went away: keep trying, never crash the station
                        log.warning("packed pose send failed: %s", exc)

        self._thread = threading.Thread(target=loop, name="pose-broadcast", daemon=True)
        self._thread.start()
        return self

    def release(self, name: str) -> None:
        """Drone `name` is done (disconnected); the broadcaster closes after the last one."""
        with self._cond:
            self._released.add(name)
            last = self._released >= set(self.ids)
        if last:
            self.close()

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        with self._cond:
            self._cond.notify()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        self.transport.close()


def radio_address_id(uri: str) -> int:
    """The firmware's id for packed poses: the last byte of the radio address (E7 by default)."""
    m = re.match(r"^radio://[^/]+/\d+/[^/]+/([0-9A-Fa-f]{2,10})", uri)
    return int(m.group(1)[-2:], 16) if m else 0xE7


def packed_ids(drones: list[tuple[str, str]], sim_ids: dict[str, int] | None = None) -> dict[tuple, dict[str, int]]:
    """Group drones by broadcast medium (dongle, channel, rate; or the sim radio) with their ids."""
    groups: dict[tuple, dict[str, int]] = {}
    udp = [n for n, u in drones if u.startswith("udp://")]
    for k, n in enumerate(udp):
        groups.setdefault(("udp",), {})[n] = (sim_ids or {}).get(n, k + 1)
    for n, u in drones:
        m = re.match(r"^radio://(\d+)/(\d+)/(250K|1M|2M)", u)
        if m:
            groups.setdefault((int(m.group(1)), int(m.group(2)), m.group(3)), {})[n] = radio_address_id(u)
    return groups


def broadcasters_for(drones: list[tuple[str, str]], cfg: RadioConfig, sim_ids: dict[str, int] | None = None
                     ) -> dict[str, PoseBroadcaster]:
    """drone name -> the `PoseBroadcaster` its poses go through (empty when packing is off).

    Simulated drones (udp://) are packed only when `cfg.sim_broadcast` names the sim's
    broadcast port; real radios broadcast on the dongle's channel."""
    if not cfg.pack_poses:
        return {}
    out: dict[str, PoseBroadcaster] = {}
    for key, ids in packed_ids(drones, sim_ids).items():
        if key == ("udp",):
            if not cfg.sim_broadcast:
                continue
            b = PoseBroadcaster(ids, UdpBroadcast(cfg.sim_broadcast))
        else:
            dev, ch, rate = key
            try:
                b = PoseBroadcaster(ids, CrazyradioBroadcast(dev, ch, rate))
            except Exception as exc:
                raise DriverError(f"radio://{dev}: cannot open the Crazyradio for packed poses: {exc}") from None
        b.start(cfg.pose_hz)
        out.update({n: b for n in ids})
    return out


def check_radio_budget(cfg, where: str = "config") -> list[str]:
    """`groundstation check` / start-up: per-radio load lines for a station config; raises
    DriverConfigError with the numbers when a radio is overloaded or packed ids collide."""
    radio: RadioConfig = cfg.radio
    drones = [(d.name, d.uri) for d in cfg.drones if d.driver == "crazyflie"]
    if radio.pack_poses:
        for ids in packed_ids(drones).values():
            seen: dict[int, str] = {}
            for n, i in ids.items():
                if i in seen:
                    raise DriverConfigError(f"{where}: drone {n}: packed poses need distinct last address bytes per "
                                      f"radio channel; {n} and {seen[i]} both end in {i:02X}")
                seen[i] = n
    loads = check_budget(drones, radio, where)
    return [ld.describe() for ld in loads] or ["no budgeted radio links (udp sims are not budgeted)"]
