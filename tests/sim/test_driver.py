"""SimDriver behind the Driver interface, make_sim_fleet on a SimClock, SI conversions."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from drivers import units
from drivers.base import Driver, DriverError, PoseSource
from drivers.sim import _pwm, make_sim_fleet
from groundstation.loop.clock import SimClock
from sim.config import FaultSpec, SimConfig

STARTS = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])


def _fleet(**cfg):
    clock = SimClock()
    world, drivers, mocap = make_sim_fleet(["cf1", "cf2"], STARTS, clock, SimConfig(**cfg), seed=3)
    for d in drivers.values():
        d.connect()
    return clock, world, drivers, mocap


def _fly(clock, seconds, tick):
    t = clock.now()
    for _ in range(int(round(seconds / 0.01))):
        t = round(t + 0.01, 9)
        clock.sleep_until(t)
        tick()


def test_fleet_implements_the_interfaces_and_runs_in_lockstep():
    clock, world, drivers, mocap = _fleet()
    assert all(isinstance(d, Driver) for d in drivers.values()) and isinstance(mocap, PoseSource)
    clock.sleep_until(0.5)
    assert world.t == pytest.approx(0.5) and set(mocap.latest()) == {"cf1", "cf2"}
    tel = drivers["cf1"].telemetry()
    assert tel.onboard_state == "locked" and tel.connected and tel.link_quality == 1.0 and 3.9 < tel.battery_v < 4.2


def test_commands_need_a_connection():
    clock = SimClock()
    _, drivers, _ = make_sim_fleet(["cf1"], STARTS[:1], clock, SimConfig(), seed=1)
    with pytest.raises(DriverError, match="cf1: not connected"):
        drivers["cf1"].send_attitude(0, 0, 0, 0)


def test_thrust_conversion_matches_drivers_units():
    for thrust in np.linspace(0.0, 0.7, 141):
        assert _pwm(float(thrust)) == units.attitude_to_cflib(0.1, -0.2, 0.3, float(thrust))[3]


def test_si_attitude_roll_moves_minus_y_through_the_driver():
    clock, world, drivers, mocap = _fleet()
    d = drivers["cf1"]
    m, g = world.params.mass, world.params.g
    d.send_attitude(0.0, 0.0, 0.0, 0.0)

    def climb():
        p = mocap.latest()["cf1"].position
        d.send_attitude(0.0, 0.0, 0.0, m * (g + 3.0 * (1.0 - p[2]) - 2.0 * world.velocities[0, 2]))
        drivers["cf2"].send_attitude(0, 0, 0, 0)

    _fly(clock, 3.0, climb)
    y0 = world.positions[0, 1]

    def roll():
        p = mocap.latest()["cf1"].position
        d.send_attitude(math.radians(5), 0.0, 0.0, m * (g + 3.0 * (1.0 - p[2]) - 2.0 * world.velocities[0, 2]) / math.cos(math.radians(5)))

    _fly(clock, 1.0, roll)
    assert world.positions[0, 1] - y0 < -0.05
    assert d.telemetry().onboard_state == "flying"


def test_onboard_flight_with_extpose_through_the_driver():
    clock, world, drivers, mocap = _fleet()
    d = drivers["cf1"]
    plan = [(np.array([0.0, 0.0, 0.8]), 4.0), (np.array([0.8, 0.5, 0.8]), 4.0)]
    t_start = clock.now()
    for target, dur in plan:
        start = world.positions[0].copy()
        t0 = clock.now()

        def tick():
            pose = mocap.latest()["cf1"]
            d.send_external_pose(pose)
            a = min((clock.now() - t0) / 2.0, 1.0)
            d.send_position(start + a * (target - start), math.radians(30))

        _fly(clock, dur, tick)
        assert np.linalg.norm(world.positions[0] - target) < 0.1  # firmware z PI overshoot unwinding
    assert abs(math.degrees(world.yaws[0]) - 30) < 2
    assert world.fwi[0, 5] == 1  # the estimator ran on the extposes it was sent

    def vel():
        d.send_external_pose(mocap.latest()["cf1"])
        d.send_velocity(np.array([0.0, -0.25, 0.0]), 0.0)

    _fly(clock, 2.0, vel)
    assert world.velocities[0, 1] == pytest.approx(-0.25, abs=0.05)
    d.notify_setpoint_stop()
    _fly(clock, 0.1, lambda: None)
    assert d.telemetry().onboard_state == "locked"
    assert clock.now() - t_start == pytest.approx(10.1)


def test_telemetry_under_packet_loss_and_link_loss():
    clock, world, drivers, mocap = _fleet(faults=[FaultSpec("packet_loss", "cf1", at=0.0, magnitude=0.25),
                                                  FaultSpec("link_loss", "cf2", at=1.0, duration=1.0)])
    clock.sleep_until(0.5)
    assert drivers["cf1"].telemetry().link_quality == pytest.approx(0.75)
    tel = drivers["cf2"].telemetry()
    clock.sleep_until(1.5)
    lost = drivers["cf2"].telemetry()
    assert not lost.connected and lost.link_quality == 0.0 and lost.t == tel.t  # stale
    drivers["cf2"].disconnect()
    with pytest.raises(DriverError, match="link loss"):
        drivers["cf2"].connect()
    clock.sleep_until(2.5)
    drivers["cf2"].connect()
    assert drivers["cf2"].telemetry().connected


def test_disconnect_stops_a_flying_drone():
    clock, world, drivers, mocap = _fleet()
    _fly(clock, 2.0, lambda: drivers["cf1"].send_position(np.array([0.0, 0.0, 0.5]), 0.0))
    drivers["cf1"].disconnect()
    _fly(clock, 0.05, lambda: None)
    assert np.all(world.motor_pwm[0] == 0)


def test_realtime_clock_paces_the_simulation():
    clock = SimClock(realtime=True)
    world, drivers, mocap = make_sim_fleet(["cf1"], STARTS[:1], clock, SimConfig(), seed=1)
    clock.resync()  # paced from here: building the world (compiled kernels loading) may take over a tick
    t0 = time.monotonic()
    for k in range(20):
        clock.sleep_until((k + 1) * 0.01)
    assert time.monotonic() - t0 >= 0.19 and world.t == pytest.approx(0.2)


def test_yaw_rates_through_the_driver_turn_counter_clockwise():
    clock, world, drivers, mocap = _fleet()
    _fly(clock, 3.0, lambda: [d.send_position(np.array([world.positions[k, 0], 0.0, 0.8]), 0.0)
                              for k, d in enumerate(drivers.values())])
    m, g = world.params.mass, world.params.g
    drivers["cf1"].send_attitude(0, 0, 0, 0)

    def turn():
        p = mocap.latest()["cf1"].position
        drivers["cf1"].send_attitude(0.0, 0.0, 0.5, m * (g + 3.0 * (0.8 - p[2]) - 2.0 * world.velocities[0, 2]))
        drivers["cf2"].send_velocity(np.zeros(3), 0.5)

    _fly(clock, 1.0, turn)
    assert np.all(world.yaws > 0.25)  # SI +0.5 rad/s is CCW in attitude and velocity mode alike
