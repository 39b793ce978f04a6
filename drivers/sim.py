"""The simulated drone behind the `drivers.base.Driver` interface.

`SimDriver` converts SI commands to what cflib would send (drivers.units) and hands them to
the world's command inbox (`sim.world.SimWorld`), so the firmware model decodes exactly
the real wire values. Radio faults act in the world: packet_loss drops packets, link_loss
drops everything and `telemetry().connected` turns false (the last telemetry received is
returned, stale). `make_sim_fleet` builds world, drivers and simulated mocap and registers
`world.advance` on a `SimClock`, so the fleet loop runs in lockstep with the physics
(SimClock(realtime=False): as fast as possible; realtime=True: paced to the wall clock).
"""
from __future__ import annotations

import math

import numpy as np

from drivers import units
from drivers.base import DriverError, Pose, Telemetry, TelemetryTable
from sim.config import SimConfig
from sim.mocap import SimMocap
from sim.world import SimWorld

_SQRT_B2 = units.THRUST_B * units.THRUST_B
_4A = 4.0 * units.THRUST_A
_2A = 2.0 * units.THRUST_A


def _pwm(thrust_n: float) -> int:
    """units.thrust_to_pwm + attitude_to_cflib's rounding for one float, in plain math (the
    numpy version costs ~15 us a call, this sits in the 100 Hz per-drone path)."""
    f = thrust_n * 0.25 - units.THRUST_C
    if f <= 0.0:  # thrust_to_pwm clamps F - c at 0: pwm 0
        return 0
    pwm = (-units.THRUST_B + math.sqrt(_SQRT_B2 + _4A * f)) / _2A  # same operations as units
    p = round(pwm if pwm < units.PWM_MAX else units.PWM_MAX)
    return 0 if p < units.PWM_MIN_EFFECTIVE else p


class SimDriver:
    """Driver for drone `index` (named `name`) of a SimWorld."""

    links_changed = 0  # connected set or cleared on any SimDriver so far (SimDriverGroup caches on it)

    def __init__(self, world: SimWorld, index: int, name: str) -> None:
        self.world = world
        self.index = index
        self.name = name
        self._connected = False
        self._last: Telemetry | None = None

    @property
    def connected(self) -> bool:
        return self._connected

    @connected.setter
    def connected(self, value: bool) -> None:
        self._connected = value
        SimDriver.links_changed += 1

    # ---- link ------------------------------------------------------------------------------
    def connect(self, timeout: float = 5.0) -> None:
        if not self.world.link_up(self.index):
            raise DriverError(f"{self.name}: no answer from the drone (simulated link loss)")
        self.connected = True
        self._last = self._fresh()

    def disconnect(self) -> None:
        if self.connected and self.world.onboard_state(self.index) in ("flying", "watchdog_level"):
            self.world.send_stop_setpoint(self.index)
        self.connected = False

    def _check(self) -> None:
        if not self.connected:
            raise DriverError(f"{self.name}: not connected")

    # ---- commands (SI in, cflib units out) --------------------------------------------------
    def send_attitude(self, roll: float, pitch: float, yaw_rate: float, thrust: float) -> None:
        self._check()
        # == units.attitude_to_cflib(roll, pitch, yaw_rate, thrust), scalar fast path
        self.world.send_setpoint(self.index, math.degrees(roll), math.degrees(pitch),
                                 -math.degrees(yaw_rate), _pwm(float(thrust)))

    def send_velocity(self, velocity: np.ndarray, yaw_rate: float) -> None:
        self._check()
        v = velocity
        self.world.send_velocity_world_setpoint(self.index, float(v[0]), float(v[1]), float(v[2]),
                                                units.yaw_rate_to_cflib_world(yaw_rate))

    def send_position(self, position: np.ndarray, yaw: float) -> None:
        self._check()
        p = position
        self.world.send_position_setpoint(self.index, float(p[0]), float(p[1]), float(p[2]), units.yaw_to_cflib(yaw))

    def send_external_pose(self, pose: Pose) -> None:
        self._check()
        p, q = pose.position, pose.quaternion
        self.world.send_extpose(self.index, float(p[0]), float(p[1]), float(p[2]),
                                float(q[0]), float(q[1]), float(q[2]), float(q[3]))

    def notify_setpoint_stop(self) -> None:
        self._check()
        self.world.send_notify_setpoint_stop(self.index)

    def stop(self) -> None:
        self._check()
        self.world.send_stop_setpoint(self.index)

    # ---- telemetry --------------------------------------------------------------------------
    def _fresh(self) -> Telemetry:
        w, i = self.world, self.index
        battery, state = w.status()
        return Telemetry(w.t, battery[i], 1.0 - float(w.packet_loss[i]), state[i], True)

    def telemetry(self) -> Telemetry:
        """Fresh values while the link is up; under link loss the last ones, connected=False."""
        if self.connected and self.world.link_up(self.index):
            self._last = self._fresh()
            return self._last
        last = self._last or Telemetry(t=self.world.t, battery_v=0.0, link_quality=0.0, onboard_state="locked")
        return Telemetry(t=last.t, battery_v=last.battery_v, link_quality=0.0,
                         onboard_state=last.onboard_state, connected=False)


class SimDriverGroup:
    """`drivers.base.DriverGroup` over the SimDrivers of one world: a tick's attitude setpoints
    as one array of packets (telemetry reads the world's status table, made once per step)."""

    def __init__(self, world: SimWorld, drivers: list[SimDriver]) -> None:
        self.world = world
        self.drivers = list(drivers)
        self.names = [d.name for d in self.drivers]
        self._index = np.array([d.index for d in self.drivers], dtype=np.int64)
        self._last_t = np.full(len(self.drivers), np.nan)  # what each drone sent last (its link may go down)
        self._last_v = np.zeros(len(self.drivers))
        self._last_state: list[str] = []
        self._identity = bool(np.array_equal(self._index, np.arange(len(self._index))))
        self._links_seen = -1  # SimDriver.links_changed when `_connected` was read
        self._connected = np.zeros(len(self.drivers), dtype=bool)  # each driver's `connected`
        self._all_connected = False

    def _links(self) -> np.ndarray:
        """Every driver's `connected` (read again only after some SimDriver's changed)."""
        if self._links_seen != SimDriver.links_changed:
            self._links_seen = SimDriver.links_changed
            self._connected = np.array([d.connected for d in self.drivers], dtype=bool)
            self._all_connected = bool(self._connected.all())
        return self._connected

    def send_attitudes(self, rows: np.ndarray, attitude: np.ndarray) -> None:
        rows = np.asarray(rows, dtype=np.int64)
        if not len(rows):
            return
        connected = self._links()
        if not self._all_connected:
            closed = [r for r in rows.tolist() if not connected[r]]
            if closed:
                self.drivers[closed[0]]._check()  # DriverError naming the drone, as send_attitude raises
        self.world.send_setpoints(rows if self._identity else self._index[rows], units.attitudes_to_cflib(attitude))

    def telemetry_table(self) -> TelemetryTable:
        """Every drone's `SimDriver.telemetry()` as one table, from the world's status table (made
        once per physics step) in a few array operations: fresh values where the link is up, the
        last ones received (link quality 0, connected False) where it is not."""
        w = self.world
        connected = self._links()
        if self._identity and self._all_connected and w.link_up_all():  # the usual case: all fresh
            v, states = w.status_arrays()
            self._last_t.fill(w.t)
            self._last_v[:] = v
            self._last_state = states
            return TelemetryTable(self._last_t.copy(), v, w.link_quality.copy(), states, connected.copy())
        battery, states = w.status()
        v = np.array(battery)
        if not self._identity:
            v, states = v[self._index], [states[i] for i in self._index.tolist()]
        up = connected & ~w.link_down[self._index]
        if np.count_nonzero(up) == len(up):
            self._last_t[:], self._last_v[:], self._last_state = w.t, v, states
            return TelemetryTable(np.full(len(up), w.t), v, 1.0 - w.packet_loss[self._index], states, up)
        self._last_t[up], self._last_v[up] = w.t, v[up]
        last = list(self._last_state) if len(self._last_state) == len(up) else list(states)
        for k in up.nonzero()[0].tolist():
            last[k] = states[k]
        self._last_state = last
        never = ~up & np.isnan(self._last_t)
        for k in never.nonzero()[0].tolist():  # down before its first table: the driver's own last values
            x = self.drivers[k].telemetry()
            self._last_t[k], self._last_v[k], last[k] = x.t, x.battery_v, x.onboard_state
        quality = np.where(up, 1.0 - w.packet_loss[self._index], 0.0)
        return TelemetryTable(self._last_t.copy(), self._last_v.copy(), quality, list(last), up)


def make_sim_fleet(names: list[str], starts: np.ndarray, clock, config: SimConfig | None = None,
                   seed: int | None = None) -> tuple[SimWorld, dict[str, SimDriver], SimMocap]:
    """One SimWorld for `names` at `starts` (n, 3), a SimDriver per drone and a SimMocap;
    `world.advance` is registered on `clock` (a groundstation.loop.clock.SimClock)."""
    config = config or SimConfig()
    world = SimWorld(list(names), np.asarray(starts, dtype=float), config, seed)
    drivers = {name: SimDriver(world, i, name) for i, name in enumerate(world.names)}
    mocap = SimMocap(world, world.names, config, seed)
    world.advance(clock.now())  # sim time = clock time (drones wait on the floor if it starts late)
    clock.add_listener(world.advance)
    return world, drivers, mocap
