"""Station configuration (`config/*.toml`), validated into dataclasses at the edge.

Each component owns the dataclass of its own table (`[sim]` -> sim.config.SimConfig,
`[control]` -> groundstation.control.config.ControlConfig, `[radio]` ->
drivers.radio.RadioConfig); this module composes them. `load_config(path)` raises
`ConfigError` naming the file and field for any bad value.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from groundstation.core import schema
from drivers.radio import RadioConfig
from sim.config import SimConfig

from groundstation.core.arena import Arena
from groundstation.control.config import ControlConfig, DroneGains
from groundstation.coverage.scenario import EventClass
from groundstation.dispatch.dispatcher import DispatchConfig
from groundstation.dispatch.geometry import SeparationConfig
from groundstation.planning.grid import PlannerConfig
from groundstation.safety.config import SafetyConfig
from groundstation.core.errors import ConfigError

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")
_URI = re.compile(r"^(radio|usb|udp|tcp|serial|sim)://\S*$")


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

    def validate(self) -> None:
        if not 10.0 <= self.rate <= 500.0:
            raise ValueError(f"rate: must be within 10..500 Hz, got {self.rate}")
        if not 0.1 <= self.takeoff_height <= 3.0:
            raise ValueError(f"takeoff_height: must be within 0.1..3 m, got {self.takeoff_height}")
        for name in ("takeoff_speed", "landing_speed"):
            v = getattr(self, name)
            if not 0.05 <= v <= 2.0:
                raise ValueError(f"{name}: must be within 0.05..2 m/s, got {v}")
        if self.max_duration < 0:
            raise ValueError("max_duration: must be >= 0")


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
        if self.uri and not _URI.match(self.uri):
            raise ValueError(f"uri: {self.uri!r} is not a cflib URI (radio://, usb://, udp://, ...)")
        if len(self.start) != 3:
            raise ValueError(f"start: needs 3 entries [x, y, z], got {len(self.start)}")
        if not 0.05 <= self.speed <= 3.0:
            raise ValueError(f"speed: must be within 0.05..3 m/s, got {self.speed}")


@dataclass(frozen=True)
class MocapSection:
    """`[mocap]`: the pose source. `sim` uses the simulator's mocap."""

    kind: Literal["sim", "optitrack", "vicon", "qualisys", "vrpn", "mock"] = "sim"
    host: str = ""
    options: dict[str, str] = field(default_factory=dict)  # extra motioncapture connection options

    def validate(self) -> None:
        if self.kind not in ("sim", "mock") and not self.host:
            raise ValueError(f"host: mocap kind {self.kind!r} needs the host name or address of the mocap server")


@dataclass(frozen=True)
class BusSection:
    """`[bus]`: the Zenoh session. Defaults: peer, loopback only, no multicast scouting."""

    mode: Literal["peer", "client"] = "peer"
    listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    connect: list[str] = field(default_factory=list)
    prefix: str = "gs"
    multicast_scouting: bool = False
    timestamping: bool = True  # stamp every sample with the publisher's clock (latency, ordering)
    zenoh: dict[str, str] = field(default_factory=dict)  # extra zenoh config: json5 key -> json5 value

    def validate(self) -> None:
        if not re.match(r"^[A-Za-z0-9_-]+(/[A-Za-z0-9_-]+)*$", self.prefix):
            raise ValueError(f"prefix: {self.prefix!r} must be key chunks of letters, digits, _ or - separated by /")
        if self.mode == "client" and not self.connect:
            raise ValueError("connect: client mode needs at least one router endpoint, e.g. tcp/192.0.2.1:7447")
        for ep in [*self.listen, *self.connect]:
            if not re.match(r"^(tcp|udp|tls|quic|unixsock-stream|ws)/\S+$", ep):
                raise ValueError(f"listen: endpoint {ep!r} must look like tcp/127.0.0.1:7447")


@dataclass(frozen=True)
class RecordingSection:
    """`[recording]`: every bus topic to one MCAP file per run."""

    enabled: bool = True
    folder: str = "recordings"
    flush_interval: float = 0.5  # s; a killed process loses at most this much (plus one tick)
    foxglove: bool = True  # also record the Foxglove-schema view (poses at 10 Hz, scene updates)

    def validate(self) -> None:
        if not 0.05 <= self.flush_interval <= 1.0:
            raise ValueError("flush_interval: must be within 0.05..1 s")


@dataclass(frozen=True)
class MissionSection:
    """`[mission]`: the group system and the demo's event stream."""

    enabled: bool = True
    events: list[EventClass] = field(default_factory=lambda: [EventClass(m=1, rate=1.0, density="uniform")])
    event_rate: float = 0.2  # events per second of the Poisson stream
    event_count: int = 0  # events the stream generates (0: only events from the bus / CLI)
    first_event: float = 5.0  # s after the group system starts
    service_time: float = 3.0  # s each event keeps its UAVs
    service: Literal["fixed", "exponential"] = "fixed"
    coverage_method: Literal["fast", "algorithm3"] = "fast"
    coverage_restarts: int = 4
    coverage_cache: str = ""  # folder; "" = ~/.cache/groundstation/coverage
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    # UAVs sharing a point stand 0.6 m apart: beyond the default avoidance radius (0.5 m)
    dispatch: DispatchConfig = field(default_factory=lambda: DispatchConfig(separation=SeparationConfig(distance=0.6)))

    def validate(self) -> None:
        if not self.events:
            raise ValueError("events: at least one [[mission.events]] class is needed")
        if not 0 < self.event_rate <= 100:
            raise ValueError(f"event_rate: must be within (0, 100] events/s, got {self.event_rate}")
        if self.event_count < 0:
            raise ValueError("event_count: must be >= 0")
        if self.service_time < 0:
            raise ValueError("service_time: must be >= 0 s")
        if self.first_event < 0:
            raise ValueError("first_event: must be >= 0 s")
        if self.coverage_restarts < 1:
            raise ValueError("coverage_restarts: must be >= 1")


@dataclass(frozen=True)
class StationConfig:
    """A whole station config file."""

    arena: Arena
    drones: list[DroneSection]
    station: StationSection = field(default_factory=StationSection)
    mocap: MocapSection = field(default_factory=MocapSection)
    bus: BusSection = field(default_factory=BusSection)
    recording: RecordingSection = field(default_factory=RecordingSection)
    sim: SimConfig = field(default_factory=SimConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    radio: RadioConfig = field(default_factory=RadioConfig)
    mission: MissionSection = field(default_factory=MissionSection)
    safety: SafetyConfig = field(default_factory=SafetyConfig)

    _aliases = {"drone": "drones"}

    def validate(self) -> None:
        if not self.drones:
            raise ValueError("drone: at least one [[drone]] table is needed")
        names = [d.name for d in self.drones]
        for k, name in enumerate(names):
            if names.index(name) != k:
                raise ValueError(f"drone[{k}].name: {name!r} is used twice")
        dim = self.arena.dim
        if dim == 1:
            raise ValueError("arena.size: a flying arena needs 2 or 3 axes")
        size = np.array(list(self.arena.size) + ([3.0] if dim == 2 else []))
        for k, d in enumerate(self.drones):
            p = np.array(d.start)
            if np.any(p < 0) or np.any(p > size):
                raise ValueError(f"drone[{k}].start: {d.start} lies outside the arena {list(size)}")
            if self.arena.in_obstacle(p[:dim]):
                raise ValueError(f"drone[{k}].start: {d.start} lies inside an obstacle")
        starts = np.array([d.start for d in self.drones])
        if len(starts) > 1:
            gaps = np.linalg.norm(starts[:, None, :] - starts[None, :, :], axis=-1) + np.eye(len(starts)) * 1e9
            i, j = np.unravel_index(np.argmin(gaps), gaps.shape)
            if gaps[i, j] < 0.2:
                raise ValueError(f"drone[{j}].start: closer than 0.2 m to drone[{i}] ({gaps[i, j]:.2f} m)")
        if self.mocap.kind == "sim" and any(d.driver != "sim" and not d.uri.startswith("udp://") for d in self.drones):
            raise ValueError("mocap.kind: real Crazyflies need a real mocap system (optitrack, vicon, ...); "
                             "'sim' only serves simulated Crazyflies on udp:// CRTP links (SITL)")
        for k, fault in enumerate(self.sim.faults):
            if fault.drone not in names:
                raise ValueError(f"sim.faults[{k}].drone: unknown drone {fault.drone!r} (known: {', '.join(names)})")
        sep = self.mission.dispatch.separation.distance
        if self.control.avoidance and sep <= self.control.avoidance_radius:
            raise ValueError(f"mission.dispatch.separation.distance: {sep:g} m must exceed control.avoidance_radius "
                             f"({self.control.avoidance_radius:g} m), or UAVs sharing an event push each other away")
        fence, plan = self.safety.geofence, self.mission.planner
        if fence.enabled:
            for what, clearance in (("margin", plan.drone_radius + plan.margin), ("wall_clearance", plan.wall_clearance)):
                if clearance < fence.margin + 0.05:
                    raise ValueError(f"mission.planner.{what}: planned paths keep {clearance:g} m clear, less than the "
                                     f"geofence margin {fence.margin:g} m + 0.05 m tracking tolerance; paths would trip the fence")
        from groundstation.coverage.scenario import Fleet as CoverageFleet, Scenario

        try:
            Scenario(arena=self.arena, events=list(self.mission.events),
                     fleet=CoverageFleet(n=len(self.drones))).validate()
        except ValueError as exc:
            raise ValueError(f"mission.{exc}") from None
        bodies = [d.mocap_body or d.name for d in self.drones]
        for k, b in enumerate(bodies):
            if bodies.index(b) != k:
                raise ValueError(f"drone[{k}].mocap_body: {b!r} is used twice")

    @property
    def all_sim(self) -> bool:
        return all(d.driver == "sim" for d in self.drones)

    @property
    def ceiling(self) -> float:
        """Top of the flying volume (m): the arena's z size in 3-D, else 3 m."""
        return float(self.arena.size[2]) if self.arena.dim == 3 else 3.0


def load_config(path: str | Path) -> StationConfig:
    """Read and validate a station config file; raises ConfigError naming file and field."""
    p = Path(path)
    data = schema.read_toml(p)
    return schema.load(StationConfig, data, str(p))


__all__ = ["StationConfig", "DroneSection", "load_config", "ConfigError"]
