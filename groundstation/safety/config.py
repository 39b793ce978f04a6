"""`[safety]` table: one sub-table per failsafe, every field defaulted (the table may be absent).

    [safety.mocap_loss]   gap_limit, hover_time, max_blind_time, drag
    [safety.battery]      low_v, critical_v, filter_tau, recover_v, landing_spots
    [safety.geofence]     margin, brake_decel, latency, hold_time
    [safety.crash]        max_tilt, fall_speed, debounce
    [safety.link]         min_quality, debounce

Units SI (s, m, m/s, m/s^2, rad, V). Load with `load_safety_config(data, where)`; bad values
raise ConfigError naming the file and field.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from groundstation.core import schema


def _positive(obj: object, *names: str) -> None:
    for name in names:
        v = getattr(obj, name)
        if not (v > 0 and math.isfinite(v)):
            raise ValueError(f"{name}: must be a positive finite number, got {v}")


@dataclass(frozen=True)
class MocapLossConfig:
    """Mocap loss: the estimator coasts through gaps up to `gap_limit`; beyond it the drone
    hovers on a dead-reckoned estimate for `hover_time`, then lands. After `max_blind_time`
    without mocap and still airborne, motors are cut (the estimate can no longer be trusted)."""

    enabled: bool = True
    gap_limit: float = 0.15  # s without an accepted pose before the failsafe fires
    hover_time: float = 1.0  # s of hover on the estimate before landing
    max_blind_time: float = 8.0  # s without mocap after which an airborne drone's motors are cut
    drag: float = 0.25  # 1/s, linear drag of the dead-reckoning model (Förster 2015, hover rotor speed)
    hover_thrust_tau: float = 2.0  # s, low-pass of the hover thrust learnt while mocap is good
    land_lift_bias: float = 0.015  # while landing blind, assume 1.5 % more lift than learnt: the
    # drone then reaches the floor before its estimate does, never the reverse (motors cut high)

    def validate(self) -> None:
        _positive(self, "gap_limit", "hover_time", "max_blind_time", "hover_thrust_tau")
        if not 0 <= self.land_lift_bias <= 0.1:
            raise ValueError(f"land_lift_bias: must be within 0..0.1, got {self.land_lift_bias}")
        if not 0 <= self.drag <= 5:
            raise ValueError(f"drag: must be within 0..5 1/s, got {self.drag}")
        if self.max_blind_time <= self.hover_time:
            raise ValueError("max_blind_time: must exceed hover_time (time is needed to land)")


@dataclass(frozen=True)
class BatteryConfig:
    """Low battery: below `low_v` (filtered) return to a landing spot and land; below
    `critical_v` land where the drone is. `recover_v` (a fresh battery) makes it available."""

    enabled: bool = True
    low_v: float = 3.3  # V under load
    critical_v: float = 3.1  # V
    recover_v: float = 3.8  # V at rest
    filter_tau: float = 0.5  # s, low-pass of the measured voltage (load spikes sag it briefly)
    landing_spots: list[list[float]] = field(default_factory=list)  # [x, y] m; empty: each drone's start

    def validate(self) -> None:
        _positive(self, "low_v", "critical_v", "recover_v", "filter_tau")
        if not self.critical_v < self.low_v < self.recover_v:
            raise ValueError(f"low_v: need critical_v < low_v < recover_v, got {self.critical_v}, {self.low_v}, {self.recover_v}")
        for k, s in enumerate(self.landing_spots):
            if len(s) != 2 or not all(math.isfinite(v) for v in s):
                raise ValueError(f"landing_spots[{k}]: needs 2 finite numbers [x, y], got {s}")


@dataclass(frozen=True)
class GeofenceConfig:
    """Geofence: the arena shrunk by `margin` (walls and ceiling) minus every obstacle grown by
    `margin`. A drone whose stopping point (braking at `brake_decel` after `latency`) leaves
    the fence is stopped and held for `hold_time`, then flown back inside if it is outside; a
    new path that leaves the fence is refused before it is flown. A drone flying an accepted
    path (or holding a point inside the fence) within `path_tolerance` of it is not stopping-point tested
    (it points off the path at every bend, though the path itself stays inside)."""

    enabled: bool = True
    margin: float = 0.2  # m (planned paths keep more: see PlannerConfig)
    brake_decel: float = 2.0  # m/s^2
    latency: float = 0.05  # s
    hold_time: float = 0.5  # s
    sample_step: float = 0.05  # m between checked points along a new path
    path_tolerance: float = 0.1  # m of cross-track error within which a drone counts as on its checked path

    def validate(self) -> None:
        _positive(self, "margin", "brake_decel", "hold_time", "sample_step")
        if not 0 <= self.path_tolerance <= self.margin:
            raise ValueError(f"path_tolerance: must be within 0..margin ({self.margin:g} m), got {self.path_tolerance}")
        if not 0 <= self.latency <= 1:
            raise ValueError(f"latency: must be within 0..1 s, got {self.latency}")


@dataclass(frozen=True)
class CrashConfig:
    """Crash / motor failure seen from mocap and the estimate: tilt above `max_tilt` or a fall
    faster than `fall_speed`, for `debounce` s -> motors off, work reassigned."""

    enabled: bool = True
    max_tilt: float = 1.0  # rad (the controller never commands more than ~0.35)
    fall_speed: float = 1.2  # m/s downwards (landing descends at ~0.25)
    debounce: float = 0.04  # s

    def validate(self) -> None:
        _positive(self, "max_tilt", "fall_speed")
        if self.max_tilt >= math.pi:
            raise ValueError("max_tilt: must be below pi rad")
        if not 0 <= self.debounce <= 1:
            raise ValueError("debounce: must be within 0..1 s")


@dataclass(frozen=True)
class LinkConfig:
    """Radio link: loss is handled by the fleet (state lost, no commands until back, then idle);
    this reports it, reassigns the drone's work and warns below `min_quality` for `debounce` s."""

    enabled: bool = True
    min_quality: float = 0.5  # 0..1
    debounce: float = 1.0  # s
    airborne_height: float = 0.15  # m: a reconnected drone above this (mocap) is landed under control

    def validate(self) -> None:
        if not 0 <= self.min_quality <= 1:
            raise ValueError(f"min_quality: must be within 0..1, got {self.min_quality}")
        if not 0 <= self.debounce <= 60:
            raise ValueError("debounce: must be within 0..60 s")
        if not 0.05 <= self.airborne_height <= 1:
            raise ValueError("airborne_height: must be within 0.05..1 m")


@dataclass(frozen=True)
class SafetyConfig:
    """The station config's `[safety]` table."""

    mocap_loss: MocapLossConfig = field(default_factory=MocapLossConfig)
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    geofence: GeofenceConfig = field(default_factory=GeofenceConfig)
    crash: CrashConfig = field(default_factory=CrashConfig)
    link: LinkConfig = field(default_factory=LinkConfig)


def load_safety_config(data: dict | None, where: str = "config") -> SafetyConfig:
    """Validate a `[safety]` table (None or {} -> all defaults); ConfigError names file and field."""
    return schema.load(SafetyConfig, data or {}, where, "safety")
