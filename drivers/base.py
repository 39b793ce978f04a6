"""The driver interface: one small surface, the same for real and simulated drones.

The ground station talks to drones only through `Driver` (commands and telemetry of one
drone) and `PoseSource` (motion capture, real or simulated). Everything here is SI:
metres, m/s, radians, rad/s, newtons, volts, seconds. Conversion to cflib units happens
inside the Crazyflie driver (see `drivers.units`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class Pose:
    """A rigid-body pose from motion capture: time (s), position (m), quaternion (x, y, z, w)."""

    t: float
    position: np.ndarray
    quaternion: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))


@dataclass(frozen=True)
class Telemetry:
    """What a drone reports about itself.

    `onboard_state`: the firmware's view, one of "locked" (thrust lock engaged), "ready",
    "flying", "watchdog_level" (no setpoint for 0.5 s: levelling out), "watchdog_cut"
    (no setpoint for 2 s: motors off, locked), "crashed", "motor_fault".
    `link_quality` in 0..1; `connected` false once the link is lost.
    """

    t: float
    battery_v: float
    link_quality: float
    onboard_state: str
    connected: bool = True


@dataclass
class TelemetryTable:
    """Every drone's latest telemetry as arrays (row i is drone i): what the fleet loop and
    the failsafes read each tick without one `Telemetry` object per drone. `table[i]` is
    drone i's `Telemetry`."""

    t: np.ndarray  # (n,) s
    battery_v: np.ndarray  # (n,) V
    link_quality: np.ndarray  # (n,) 0..1
    onboard_state: list[str]
    connected: np.ndarray  # (n,) bool

    @classmethod
    def of(cls, telemetry: "list[Telemetry]") -> "TelemetryTable":
        return cls(np.array([x.t for x in telemetry], dtype=float),
                   np.array([x.battery_v for x in telemetry], dtype=float),
                   np.array([x.link_quality for x in telemetry], dtype=float),
                   [x.onboard_state for x in telemetry], np.array([x.connected for x in telemetry], dtype=bool))

    def __len__(self) -> int:
        return len(self.onboard_state)

    def __getitem__(self, i: int) -> Telemetry:
        return Telemetry(float(self.t[i]), float(self.battery_v[i]), float(self.link_quality[i]),
                         self.onboard_state[i], bool(self.connected[i]))

    def __iter__(self):
        return (self[i] for i in range(len(self)))


@runtime_checkable
class Driver(Protocol):
    """Commands to and telemetry from one drone."""

    name: str

    def connect(self, timeout: float = 5.0) -> None:
        """Open the link; raises `DriverError` if the drone cannot be reached in `timeout` s."""

    def disconnect(self) -> None:
        """Stop the motors if flying, then close the link."""

    def send_attitude(self, roll: float, pitch: float, yaw_rate: float, thrust: float) -> None:
        """Attitude setpoint: roll, pitch (rad), yaw rate (rad/s, CCW), collective thrust (N).

        As on the real firmware, thrust stays locked until one setpoint with zero thrust arrives.
        """

    def send_velocity(self, velocity: np.ndarray, yaw_rate: float) -> None:
        """World-frame velocity setpoint (m/s) and yaw rate (rad/s) for the onboard controller."""

    def send_position(self, position: np.ndarray, yaw: float) -> None:
        """World-frame position setpoint (m) and yaw (rad) for the onboard controller."""

    def send_external_pose(self, pose: Pose) -> None:
        """Feed a mocap pose to the onboard estimator (for the onboard velocity/position modes)."""

    def notify_setpoint_stop(self) -> None:
        """Tell the firmware streaming has ended (before high-level commands or landing)."""

    def stop(self) -> None:
        """Emergency: motors off now."""

    def telemetry(self) -> Telemetry:
        """The latest telemetry received from the drone."""


@runtime_checkable
class DriverGroup(Protocol):
    """Optional fast path of a backend whose drones share one object (the simulator has it):
    the fleet's per-tick commands and telemetry in one call instead of one per drone.
    Row i is drone `names[i]`; the same semantics as the per-drone `Driver` calls."""

    names: list[str]

    def send_attitudes(self, rows: np.ndarray, attitude: np.ndarray) -> None:
        """`Driver.send_attitude` for drones `rows` (k,): attitude (k, 4) roll, pitch (rad), yaw rate
        (rad/s), thrust (N)."""

    def telemetry_table(self) -> TelemetryTable:
        """`Driver.telemetry()` of every drone, in `names` order, as one table."""


@runtime_checkable
class PoseSource(Protocol):
    """Motion capture: latest pose of every tracked rigid body, by body name."""

    def latest(self) -> dict[str, Pose]:
        """Most recent pose of each body seen so far (bodies never seen are absent)."""

    def close(self) -> None:
        """Release the connection."""


@runtime_checkable
class PoseArrays(Protocol):
    """Optional fast path of a PoseSource (the simulated mocap has it): every body's latest
    pose as arrays, no Pose objects. Row j is body `names[j]`; `seen[j]` false until its first pose."""

    names: list[str]

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(t (m,) s, positions (m, 3) m, quaternions (m, 4) x y z w, seen (m,) bool)."""


class DriverError(Exception):
    """A link could not be opened or broke; the message says which drone and why."""


class DriverConfigError(DriverError, ValueError):
    """A driver setting is wrong (radio budget, URI, packed-pose ids); the message names it."""
