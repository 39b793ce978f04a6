"""Avoidance treats drones not under control as obstacles (soak collision cf10 onto cf4).

A drone landing (here straight down, as a failsafe landing in place does) above a drone
that sits on the floor, idle, must not come down onto it: the grounded drone has a valid
mocap estimate, so Algorithm 1 keeps the flying one from approaching it although the
grounded one is not flown (inactive) itself.
"""
import numpy as np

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
    assert old[0] == __import__("pytest").approx(v[0])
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
