"""Avoidance treats drones in the air that the station does not fly (lost by radio) as
obstacles, but not those lying on the floor, and widens its radius around estimates that
coast without mocap (soak: 0.177 m next to a dead-reckoned drone).

A drone whose mocap is gone is where its dead-reckoned estimate says only within a growing
error (0.27 m after 0.84 s in the soak), so neighbours keep that much more distance from
it. The closed-loop test with a radio-lost drone is tests/safety/test_lost_obstacle.py.
"""
import dataclasses

import numpy as np
import pytest

from groundstation.control.avoidance import avoid
from groundstation.control.config import ControlConfig
from groundstation.control.controller import FleetController
from groundstation.control.estimator import Estimate


def test_obstacles_are_avoided_but_not_steered():  # avoid(): the obstacle set may exceed the avoiders
    p = np.array([[0.0, 0.0, 0.7], [0.3, 0.0, 0.7]])
    v = np.array([[0.25, 0.0, 0.0], [0.0, 0.0, 0.0]])
    act = np.array([True, False])
    old, _ = avoid(p, v, 0.5, active=act)  # inactive drones are no obstacles by default
    assert old[0] == pytest.approx(v[0])
    out, mod = avoid(p, v, 0.5, active=act, obstacles=np.array([True, True]))
    assert mod[0] and not mod[1] and out[0, 0] <= 1e-12 and not out[1].any()


def _pair(z_b: float, active_b: bool):
    ctl = FleetController(2, dataclasses.replace(ControlConfig(), avoidance_predict=0.0))
    ctl.set_hold(0, [1.0, 0.0, 0.5], 0.0)  # drone 0 heads for drone 1
    est = Estimate(0.0, np.array([[0.0, 0.0, 0.5], [0.35, 0.0, z_b]]), np.zeros((2, 3)), np.zeros(2),
                   np.array([True, True]), np.zeros(2))
    return ctl.step(0.04, est, np.array([True, active_b]))


def test_controller_avoids_unflown_drones_in_the_air_not_on_the_floor():
    lost = _pair(0.5, False)  # not flown (radio lost), still in the air
    assert lost.avoiding[0] and lost.velocity_setpoint[0, 0] <= 1e-9
    floor = _pair(0.02, False)  # not flown, on the floor: a drone may land beside it
    assert not floor.avoiding[0] and floor.velocity_setpoint[0, 0] > 0.3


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


def test_a_neighbour_that_does_not_avoid_is_backed_off_from_at_its_own_speed():
    p = np.array([[0.0, 0.0, 1.0], [0.4, 0.0, 1.0]])
    v = np.zeros((2, 3))  # drone 0 wants to hover; drone 1 closes on it at 0.6 m/s
    vel = np.array([[0.0, 0.0, 0.0], [-0.6, 0.0, 0.0]])
    both = np.array([True, True])
    coop, mod = avoid(p, v, 0.5, active=both, velocity=vel, predict=0.3)
    assert not mod[0] and coop[0] == pytest.approx(v[0])  # drone 1 avoids too: hovering is enough
    out, mod = avoid(p, v, 0.5, active=np.array([True, False]), obstacles=both, velocity=vel, predict=0.3)
    assert mod[0] and out[0, 0] <= -0.6 + 1e-9  # drone 1 does not: drone 0 backs off at least as fast


def test_crossing_pairs_are_judged_at_their_closest_approach():
    p = np.array([[0.0, 0.0, 1.0], [0.3, 0.2, 1.0]])
    vel = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])  # 0.15 s from passing 0.2 m apart
    v = np.array([[1.0, 0.2, 0.0], [-1.0, 0.0, 0.0]])  # drone 0 wants to drift towards drone 1's line
    horizon_end, mod = avoid(p + 0.3 * vel, v, 0.5, passes=1)  # 0.3 s ahead they have passed
    assert not mod[0]  # judged there, the pair "moves apart" and drone 0 keeps its drift
    out, mod = avoid(p, v, 0.5, passes=1, velocity=vel, predict=0.3)
    assert mod[0] and out[0, 1] <= 1e-9  # at the closest approach (0.15 s): no speed towards drone 1
