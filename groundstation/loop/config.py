"""The loop's configuration: `[station]`, `[[drone]]`, and `LoopConfig`, the part of a
station config the fleet loop reads (the app builds it from the whole file)."""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Literal

from groundstation.control.config import ControlConfig, DroneGains
from groundstation.core.arena import Arena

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
class LoopConfig:
    """What the fleet loop needs of a station config."""

    arena: Arena
    drones: list[DroneSection]
    station: StationSection
    control: ControlConfig
    prefix: str = "gs"  # the bus key prefix
    separation: float = 0.6  # m, spacing of drones sharing a point or landing side by side

    @property
    def ceiling(self) -> float:
        """Top of the flying volume (m): the arena's z size in 3-D, else 3 m."""
        return float(self.arena.size[2]) if self.arena.dim == 3 else 3.0
