"""Avoidance treats drones not under control as obstacles (soak collision cf10 onto cf4),
and widens its radius around estimates that coast without mocap (soak: 0.177 m).

A drone landing (here straight down, as a failsafe landing in place does) above a drone
that sits on the floor, idle, must not come down onto it: the grounded drone has a valid
mocap estimate, so Algorithm 1 keeps the flying one from approaching it although the
grounded one is not flown (inactive) itself. A drone whose mocap is gone is where its
dead-reckoned estimate says only within a growing error (0.27 m after 0.84 s in the soak),
so neighbours keep that much more distance from it.
"""
import dataclasses

import numpy as np
import pytest

from groundstation.control.estimator import Estimate

from groundstation.clock import SimClock
from groundstation.control.avoidance import avoid
from groundstation.control.config import ControlConfig
from groundstation.control.controller import FleetController
from groundstation.control.estimator import FleetEstimator
from groundstation.control.flight import Loop
from groundstation.control.lissajous import sim_fleet
from groundstation.control.paths import straight_path


def test_obstacles_are_avoided_but_not_steered():
    p = np.array([[0.0, 0.0, 0.3], [0.0, 0.0, 0.0]])
    v = np.array([[0.0, 0.0, -0.25], [0.0, 0.0, 0.0]])
    act = np.array([True, False])
    old, _ = avoid(p, v, 0.5, active=act)  # inactive drones are no obstacles by default
    assert old[0] == pytest.approx(v[0])
    out, mod = avoid(p, v, 0.5, active=act, obstacles=np.array([True, True]))
    assert mod[0] and not mod[1] and out[0, 2] >= -1e-12 and not out[1].any()


def test_landing_above_a_grounded_drone_does_not_land_on_it():
    clock = SimClock()
    starts = np.array([[2.5, 2.0, 0.0], [2.0, 2.0, 0.0]])
    world, drivers, mocap = sim_fleet(["cf1", "cf2"], starts, clock, 4)
    cfg = ControlConfig()
    ctl, est = FleetController(2, cfg), FleetEstimator(["cf1", "cf2"], cfg, 0.01)
    loop = Loop(clock, drivers, mocap, ctl, est)
    loop.active[1] = False  # cf2 stays on the floor: idle, not flown, but seen by mocap
    loop.connect()
    loop.unlock()
    loop.tick()
    ctl.set_hold(0, [2.5, 2.0, 0.6], 0.0)
    assert loop.run_until(lambda e: abs(e.position[0, 2] - 0.6) < 0.02, 8.0)
    ctl.set_hold(0, [2.03, 2.0, 0.6], 0.0)  # right above cf2
    loop.run_until(lambda e: False, 4.0)
    down = straight_path([2.03, 2.0, 0.6], [2.03, 2.0, 0.0], 0.25)
    ctl.set_path(0, down.waypoints, down.speeds)
    d_min = np.inf
    for _ in range(800):  # 8 s: long enough to have landed twice over
        loop.tick()
        d_min = min(d_min, float(np.linalg.norm(world.positions[0] - world.positions[1])))
    assert not world.crashed.any()
    assert d_min > 0.3, d_min  # sim collision distance 0.1 m; avoidance radius 0.5 m


def test_radius_grows_around_a_coasting_estimate():
    p = np.array([[0.0, 0.0, 0.7], [0.65, 0.0, 0.7]])
    v = np.array([[0.5, 0.0, 0.0], [0.0, 0.0, 0.0]])
    same, mod = avoid(p, v, 0.5)
    assert not mod.any() and same[0] == pytest.approx(v[0])  # 0.65 m: outside r
    out, mod = avoid(p, v, 0.5, grow=np.array([0.0, 0.25]))
    assert mod[0] and out[0, 0] <= 1e-12  # inside r + 0.25: no approach


def _two_drones(age_b: float):
    cfg = dataclasses.replace(ControlConfig(), avoidance_predict=0.0)
    ctl = FleetController(2, cfg)
    ctl.set_hold(0, [1.6, 0.0, 0.7], 0.0)  # drone 0 flies towards drone 1's estimate
    ctl.set_hold(1, [0.7, 0.0, 0.7], 0.0)
    est = Estimate(0.0, np.array([[0.0, 0.0, 0.7], [0.7, 0.0, 0.7]]), np.zeros((2, 3)), np.zeros(2),
                   np.array([True, True]), np.array([0.0, age_b]))
    return ctl.step(0.04, est, np.array([True, True]))


def test_controller_keeps_neighbours_further_from_a_drone_without_mocap():
    seen = _two_drones(0.0)  # 0.7 m apart: Algorithm 1 (r = 0.5 m) lets drone 0 approach
    assert seen.velocity_setpoint[0, 0] > 0.3 and not seen.avoiding[0]
    blind = _two_drones(1.0)  # last pose 1 s old: r grows by min(0.35 * 1.0, 0.3) = 0.3 m
    assert blind.avoiding[0] and blind.velocity_setpoint[0, 0] <= 1e-9
