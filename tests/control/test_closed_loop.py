"""Closed loop in the simulator (drivers.sim.make_sim_fleet): the issue's flight thresholds."""
import dataclasses

import numpy as np
import pytest

from groundstation.control.config import METHODS, ControlConfig
from groundstation.control.controller import FleetController
from groundstation.control.estimator import FleetEstimator
from groundstation.control.paths import straight_path
from groundstation.loop.clock import SimClock
from groundstation.mission.closed_loop import Loop
from groundstation.mission.lissajous import compare_methods, run_crossing, run_lissajous, sim_fleet
from sim.config import FaultSpec


@pytest.mark.timeout(400)  # the first closed-loop test may also pay numba compilation of the sim
def test_lissajous_fig9_profile_velocity_mode():
    r = run_lissajous(1, ControlConfig())
    d = r.drones[0]
    assert d.max_error < 0.06 and d.rms_error < 0.02, d
    assert d.time < 1.2 * d.nominal_time  # the profile's speeds are actually flown


@pytest.mark.parametrize("mode", ["position", "onboard"])
def test_lissajous_other_modes(mode):
    d = run_lissajous(1, dataclasses.replace(ControlConfig(), mode=mode), a=0.6, b=0.6).drones[0]  # full: bench
    assert d.max_error < 0.06 and d.rms_error < 0.02, d


def test_head_on_pair_passes_and_keeps_distance():
    alone = run_crossing(1).drones[0].time
    r = run_crossing(2)
    assert all(d.time < 2 * alone for d in r.drones), ([d.time for d in r.drones], alone)
    assert r.min_distance >= 0.25, r.min_distance
    # the report's Algorithm 1 without the bias freezes head-on (section VIII)
    frozen = run_crossing(2, dataclasses.replace(ControlConfig(), avoidance_bias=0.0), timeout=15.0)
    assert all(d.time == np.inf for d in frozen.drones) and frozen.min_distance >= 0.25


def test_four_drones_through_one_point():
    r = run_crossing(4)
    assert r.min_distance >= 0.25, r.min_distance
    assert all(np.isfinite(d.time) for d in r.drones)


def test_every_path_following_method_runs():
    res = compare_methods(list(METHODS), ControlConfig(), timeout=60.0, a=0.6, b=0.6)  # full size: benchmark
    for m, r in res.items():
        d = r.drones[0]
        assert np.isfinite(d.time) and d.max_error < 0.2, (m, d)
    assert res["cross_track"].drones[0].rms_error == min(r.drones[0].rms_error for r in res.values())
    assert res["cross_track"].obstacle_clearance > 0.02


def test_estimator_bridges_mocap_dropout_in_flight():
    clock = SimClock()
    world, drivers, mocap = sim_fleet(["cf1"], np.array([[1.0, 2.0, 0.0]]), clock, 3)
    cfg = ControlConfig()
    ctl, est = FleetController(1, cfg), FleetEstimator(["cf1"], cfg, 0.01)
    loop = Loop(clock, drivers, mocap, ctl, est)
    loop.takeoff(np.array([[1.0, 2.0, 1.0]]))
    p = straight_path([1.0, 2.0, 1.0], [3.5, 2.0, 1.0], 0.5)
    ctl.set_path(0, p.waypoints, p.speeds)
    loop.run_until(lambda e: False, 2.0)
    world.inject(FaultSpec(kind="mocap_dropout", drone="cf1", at=loop.t, duration=0.3, magnitude=1.0))
    worst, lost = 0.0, 0
    for _ in range(30):
        e, _ = loop.tick()
        lost += int(e.pose_age[0] > 0.015)
        worst = max(worst, float(np.linalg.norm(e.position[0] - world.positions[0])))
    assert lost >= 25 and worst < 0.05, (lost, worst)
