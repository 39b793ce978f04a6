"""The loop's configuration: `[station]`, `[[drone]]`, and `LoopConfig`, the part of a
station config the fleet loop reads (the app builds it from the whole file)."""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Literal

from groundstation.control.config import ControlConfig, DroneGains
from groundstation.core.arena import Arena

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")
# cflib's link URIs: radio://<dongle>/<channel>/<rate>/<address>[?rate_limit=N] (the last parts optional,
# the dongle a number or a 10-hex-digit serial), usb://<n>, udp://<host>:<port>, tcp://<host>:<port>, serial://<port>
_RADIO = re.compile(r"^radio://(\d{1,2}|[0-9A-Fa-f]{10})(?:/(\d{1,3})(?:/(250K|1M|2M)(?:/([0-9A-Fa-f]{1,10}))?)?)?"
                    r"(?:\?rate_limit=(\d{1,4}))?$")
_HOST_PORT = re.compile(r"^(udp|tcp)://([A-Za-z0-9_.-]+|\[[0-9A-Fa-f:.]+\]):(\d{1,5})$")
MAX_DONGLES = 16  # radio://0 .. radio://15
RADIO_CHANNELS = 125  # Crazyradio channels 0..125 (2400..2525 MHz)


def uri_problem(uri: str) -> str | None:
    """Why `uri` is not a cflib link URI this station can open (None: it is one), in one line."""
    example = "radio://0/80/2M/E7E7E7E701"
    if uri.startswith("radio://"):
        m = _RADIO.match(uri)
        if not m:
            return f"{uri!r} is not a radio URI: radio://<dongle>/<channel>/<250K|1M|2M>/<address>, e.g. {example}"
        dongle, channel = m.group(1), m.group(2)
        if len(dongle) <= 2 and int(dongle) >= MAX_DONGLES:
            return f"{uri!r}: Crazyradio number {dongle} is outside 0..{MAX_DONGLES - 1}"
        if channel is not None and int(channel) > RADIO_CHANNELS:
            return f"{uri!r}: radio channel {channel} is outside 0..{RADIO_CHANNELS}"
        return None
    if uri.startswith("usb://"):
        m = re.match(r"^usb://(\d{1,2})$", uri)
        return None if m and int(m.group(1)) < MAX_DONGLES else f"{uri!r} is not a USB URI such as usb://0"
    if uri.startswith(("udp://", "tcp://")):
        m = _HOST_PORT.match(uri)
        if not m:
            return f"{uri!r} must look like udp://127.0.0.1:19850 (host:port)"
        if not 1 <= int(m.group(3)) <= 65535:
            return f"{uri!r}: port {m.group(3)} is outside 1..65535"
        return None
    if re.match(r"^serial://\S+$", uri) or re.match(r"^sim://\S*$", uri):
        return None
    return f"{uri!r} is not a cflib URI (radio://, usb://, udp://, tcp://, serial://), e.g. {example}"


MAX_DURATION = 86400.0  # s: `[station] max_duration` and `run --duration` (a day)


@dataclass(frozen=True)
class StationSection:
    """`[station]`: the fleet loop."""

    rate: float = 100.0  # Hz, fleet control loop
    clock: Literal["lockstep", "realtime"] = "lockstep"  # sim only; real drivers always use the wall clock
    priority: Literal["normal", "realtime"] = "normal"  # loop thread scheduling when wall-paced (priority.py)
    seed: int = 1
    takeoff_height: float = 0.5  # m
    takeoff_speed: float = 0.3  # m/s
    landing_speed: float = 0.25  # m/s
    max_duration: float = 600.0  # s, `run` stops (lands) after this much flight time; 0 = forever
    drone_telemetry_rate: float = 0.0  # Hz of the per-drone pose/state/setpoint keys; 0 = every tick
    # where a wall-paced station encodes, records and publishes the tick's telemetry: its own
    # process (app/telemetry_process.py) or the loop thread ("inline"; lockstep always is)
    telemetry: Literal["process", "inline"] = "process"
    # a wall-paced loop moves its ticks to start just after the mocap frames arrive, when they
    # come at its rate or a whole multiple / fraction of it (loop/phase.py); false: a fixed grid
    mocap_sync: bool = True

    def validate(self) -> None:
        if not 10.0 <= self.rate <= 500.0:
            raise ValueError(f"rate: must be within 10..500 Hz, got {self.rate}")
        if not 0.1 <= self.takeoff_height <= 3.0:
            raise ValueError(f"takeoff_height: must be within 0.1..3 m, got {self.takeoff_height}")
        for name in ("takeoff_speed", "landing_speed"):
            v = getattr(self, name)
            if not 0.05 <= v <= 2.0:
                raise ValueError(f"{name}: must be within 0.05..2 m/s, got {v}")
        if not (self.drone_telemetry_rate == 0 or 0 < self.drone_telemetry_rate <= self.rate):
            raise ValueError(f"drone_telemetry_rate: must be 0 (every tick) or within (0, rate = {self.rate:g}] Hz, "
                             f"got {self.drone_telemetry_rate:g}")
        if not 0 <= self.max_duration <= MAX_DURATION:
            raise ValueError(f"max_duration: must be within 0..{MAX_DURATION:g} s (0 = no limit), got {self.max_duration:g}")
        if not 0 <= self.seed < 2**32:
            raise ValueError(f"seed: must be within 0..2^32-1, got {self.seed}")


@dataclass(frozen=True)
class DroneSection:
    """`[[drone]]`: one Crazyflie, real or simulated."""

    name: str
    driver: Literal["sim", "crazyflie"] = "sim"
    uri: str = ""
    mocap_body: str = ""  # rigid-body name in the mocap system (the report's "Trackable ID")
    start: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # m, where it rests on the floor
    speed: float = 1.0  # m/s, nominal cruise speed (coverage f_i)
    gains: DroneGains = field(default_factory=DroneGains)  # per-drone controller gain overrides

    def validate(self) -> None:
        if not _NAME.match(self.name):
            raise ValueError(f"name: {self.name!r} must start with a letter and use only letters, digits, _ and - (max 32)")
        if self.driver == "crazyflie" and not self.uri:
            raise ValueError("uri: a crazyflie drone needs a cflib URI such as radio://0/80/2M/E7E7E7E701")
        problem = uri_problem(self.uri) if self.uri else None
        if problem:
            raise ValueError(f"uri: {problem}")
        if self.driver == "crazyflie" and self.uri.startswith("sim://"):
            raise ValueError(f"uri: {self.uri!r} is a simulator name, a crazyflie drone needs a cflib URI")
        if len(self.mocap_body) > 64:
            raise ValueError("mocap_body: at most 64 characters")
        if len(self.start) != 3:
            raise ValueError(f"start: needs 3 entries [x, y, z], got {len(self.start)}")
        if not 0.05 <= self.speed <= 3.0:
            raise ValueError(f"speed: must be within 0.05..3 m/s, got {self.speed}")


@dataclass(frozen=True)
class LoopConfig:
    """What the fleet loop needs of a station config."""

    arena: Arena
    drones: list[DroneSection]
    station: StationSection
    control: ControlConfig
    prefix: str = "gs"  # the bus key prefix
    separation: float = 0.6  # m, spacing of drones sharing a point or landing side by side
    wall_clearance: float = 0.25  # m, the planner keeps drones this far from the walls ([mission.planner])
    obstacle_clearance: float = 0.25  # m, and this far from obstacles (drone_radius + margin)

    @property
    def ceiling(self) -> float:
        """Top of the flying volume (m): the arena's z size in 3-D, else 3 m."""
        return float(self.arena.size[2]) if self.arena.dim == 3 else 3.0
