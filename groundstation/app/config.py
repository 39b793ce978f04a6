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

from drivers.radio import RadioConfig
from groundstation.bus.config import BusSection
from groundstation.control.config import ControlConfig
from groundstation.core import schema
from groundstation.core.arena import Arena
from groundstation.core.errors import ConfigError
from groundstation.loop.config import DroneSection, LoopConfig, StationSection
from groundstation.mission.config import MissionSection
from groundstation.recording.config import RecordingSection
from groundstation.safety.config import SafetyConfig
from sim.config import SimConfig


@dataclass(frozen=True)
class MocapSection:
    """`[mocap]`: the pose source. `sim` uses the simulator's mocap."""

    kind: Literal["sim", "optitrack", "vicon", "qualisys", "vrpn", "mock"] = "sim"
    host: str = ""
    options: dict[str, str] = field(default_factory=dict)  # extra motioncapture connection options
    connect_timeout: float = 5.0  # s to wait for the mocap server to answer at start-up

    def validate(self) -> None:
        if self.kind not in ("sim", "mock") and not self.host:
            raise ValueError(f"host: mocap kind {self.kind!r} needs the host name or address of the mocap server")
        if self.host and not re.match(r"^[A-Za-z0-9_.:\[\]-]{1,253}(:\d{1,5})?$", self.host):
            raise ValueError(f"host: {self.host!r} is not a host name or address (e.g. 192.168.1.10)")
        if not 0.5 <= self.connect_timeout <= 60:
            raise ValueError(f"connect_timeout: must be within 0.5..60 s, got {self.connect_timeout:g}")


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
                                     f"geofence margin {fence.margin:g} m + 0.05 m tracking tolerance; "
                                     "paths would trip the fence")
        from groundstation.coverage.scenario import FleetSpec, Scenario

        try:
            Scenario(arena=self.arena, events=list(self.mission.events),
                     fleet=FleetSpec(n=len(self.drones))).validate()
        except ValueError as exc:
            raise ValueError(f"mission.{exc}") from None
        from groundstation.control.config import P_GAINS

        rate = self.station.rate
        owners = [("control", self.control.base_gains())] + [(f"drone[{k}].gains", self.control.resolve(d.gains))
                                                             for k, d in enumerate(self.drones)]
        for where, gains in owners:
            for name in P_GAINS:
                v = getattr(gains, name)
                if v > rate / 2:
                    raise ValueError(f"{where}.{name}: {v:g} 1/s is too fast for a loop at station.rate {rate:g} Hz "
                                     f"(a discrete loop needs gain / rate <= 0.5: at most {rate / 2:g})")
        bodies = [d.mocap_body or d.name for d in self.drones]
        for k, b in enumerate(bodies):
            if bodies.index(b) != k:
                raise ValueError(f"drone[{k}].mocap_body: {b!r} is used twice")

    @property
    def all_sim(self) -> bool:
        return all(d.driver == "sim" for d in self.drones)

    @property
    def loop(self) -> LoopConfig:
        """The part of this config the fleet loop reads."""
        plan = self.mission.planner
        return LoopConfig(arena=self.arena, drones=self.drones, station=self.station, control=self.control,
                          prefix=self.bus.prefix, separation=self.mission.dispatch.separation.distance,
                          wall_clearance=plan.wall_clearance,
                          obstacle_clearance=max(plan.drone_radius + plan.margin, 0.5 * self.arena.resolution))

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
