"""The sim backend's batch fast path (drivers.base.DriverGroup) is the per-drone drivers, batched:
same packets, same radio faults, same trajectories bit for bit."""
from __future__ import annotations

import numpy as np
import pytest

from drivers import units
from drivers.base import DriverError, DriverGroup
from drivers.sim import SimDriverGroup, make_sim_fleet
from groundstation.loop.clock import SimClock
from sim.config import FaultSpec, SimConfig

NAMES = ["cf1", "cf2", "cf3"]
STARTS = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])


def _fly(batched: bool, seconds: float = 3.0) -> tuple[np.ndarray, list]:
    clock = SimClock()
    world, drivers, _ = make_sim_fleet(NAMES, STARTS, clock, SimConfig(), seed=7)
    group = SimDriverGroup(world, [drivers[n] for n in NAMES])
    for d in drivers.values():
        d.connect()
        d.send_attitude(0.0, 0.0, 0.0, 0.0)
    world.inject(FaultSpec("packet_loss", "cf2", at=0.5, duration=1.0, magnitude=0.4))
    world.inject(FaultSpec("link_loss", "cf3", at=1.0, duration=0.5))
    hover = world.params.mass * world.params.g
    telemetry = []
    t = 0.0
    for k in range(int(seconds / 0.01)):
        att = np.array([[0.02 * np.sin(k / 20), -0.01, 0.1, hover * 1.05]] * 3)
        att[1, 3] = hover * 1.1
        rows = np.array([0, 1, 2]) if k % 7 else np.array([0, 2])  # a drone left out now and then
        if batched:
            group.send_attitudes(rows, att[rows])
            telemetry.append(list(group.telemetry_table()))
        else:
            for r in rows:
                drivers[NAMES[r]].send_attitude(*(float(v) for v in att[r]))
            telemetry.append([drivers[n].telemetry() for n in NAMES])
        t = round(t + 0.01, 9)
        clock.sleep_until(t)
    return world.x.copy(), telemetry


def test_batched_setpoints_and_telemetry_equal_the_per_drone_drivers():
    x_one, tel_one = _fly(batched=False)
    x_all, tel_all = _fly(batched=True)
    assert np.array_equal(x_one, x_all)  # bit for bit, packet losses included
    assert tel_one == tel_all
    assert x_all[:, 2].min() > 0.3  # they really flew
    assert any(not t[2].connected for t in tel_all) and any(t[1].link_quality < 1.0 for t in tel_all)


def test_vectorised_conversion_matches_the_scalar_one():
    att = np.column_stack([np.linspace(-0.3, 0.3, 141), np.linspace(0.2, -0.2, 141), np.linspace(-1, 1, 141),
                           np.linspace(0.0, 0.7, 141)])
    got = units.attitudes_to_cflib(att)
    want = np.array([units.attitude_to_cflib(*row) for row in att])
    assert np.allclose(got[:, :3], want[:, :3], rtol=0, atol=1e-12) and np.array_equal(got[:, 3], want[:, 3])


def test_group_is_a_driver_group_and_refuses_unconnected_drones():
    clock = SimClock()
    world, drivers, _ = make_sim_fleet(NAMES, STARTS, clock, SimConfig(), seed=1)
    group = SimDriverGroup(world, [drivers[n] for n in NAMES])
    assert isinstance(group, DriverGroup) and group.names == NAMES
    drivers["cf1"].connect()
    with pytest.raises(DriverError, match="cf2: not connected"):
        group.send_attitudes(np.array([0, 1]), np.zeros((2, 4)))
