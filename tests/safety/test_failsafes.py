"""One test per failsafe, the fault injected by the simulator: the expected reaction, in time,
with no collision and no airborne drone left without commands."""
from __future__ import annotations

import numpy as np
import pytest

from groundstation.bus import messages as msg
from groundstation.core.errors import UserError
from groundstation.loop.statemachine import State
from groundstation.safety import SafetyConfig
from sim.config import FaultSpec
from tests.safety.harness import Rig, station_config


@pytest.fixture
def rig():
    made = []

    def make(cfg=None, safety=None, record=False):
        r = Rig(cfg or station_config(), safety, record)
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


def _others_hold(r: Rig, skip: int, tol: float = 0.12) -> None:
    w, f = r.world, r.fleet
    for i, s in enumerate(f.states):
        if i != skip:
            assert s == State.HOVERING, (f.names[i], s)
            assert np.linalg.norm(w.positions[i] - f.targets[i]) < tol, (f.names[i], w.positions[i], f.targets[i])


def _safe(r: Rig, min_sep: float = 0.3) -> None:
    assert not r.monitor.uncommanded, r.monitor.uncommanded[:5]
    assert not r.sim_events("crash"), r.sim_events("crash")
    assert r.monitor.min_sep > min_sep, r.monitor.min_sep


def test_mocap_loss_hovers_on_the_estimate_then_lands(rig):
    cfg = SafetyConfig()
    r = rig()
    r.hover_all()
    t_fault = r.t + 0.5
    r.world.inject(FaultSpec("mocap_dropout", "cf2", at=t_fault, magnitude=1.0))
    r.run_for(0.5 + 0.4)
    t_lost = r.monitor.first("mocap_lost", "cf2")
    assert t_fault + cfg.mocap_loss.gap_limit - 0.02 <= t_lost <= t_fault + cfg.mocap_loss.gap_limit + 0.03
    assert r.fleet.states[1] == State.HOVERING and ("cf2", "mocap_loss") in r.unavailable
    z_hold = r.world.positions[1, 2]
    r.run_until(lambda fl: fl.states[1] == State.IDLE, 10)
    t_land = r.monitor.first("mocap_land", "cf2")
    assert abs(t_land - (t_lost + cfg.mocap_loss.hover_time)) < 0.03
    assert r.fleet.states[1] == State.IDLE
    r.run_for(0.5)
    w = r.world
    assert w.positions[1, 2] < 0.02, w.positions[1]  # on the floor, not cut above it
    assert np.linalg.norm(w.positions[1, :2] - [1.8, 0.8]) < 0.3  # landed below where it was
    assert 0.3 < z_hold < 0.7
    _others_hold(r, 1)
    _safe(r)


def test_short_mocap_gap_is_bridged_by_the_estimator(rig):
    r = rig()
    r.hover_all()
    r.world.inject(FaultSpec("mocap_dropout", "cf1", at=r.t + 0.2, duration=0.1, magnitude=1.0))
    r.run_for(2.0)
    assert "mocap_lost" not in r.monitor.kinds("cf1")
    _others_hold(r, -1)
    _safe(r)


def test_low_battery_returns_to_its_spot_and_lands(rig):
    r = rig()
    r.hover_all()
    f = r.fleet
    f.goto(0, np.array([1.5, 3.0, 0.8]))
    r.run_until(lambda fl: fl.states[0] == State.HOVERING, 15)
    t_fault = r.t
    r.world.inject(FaultSpec("battery_drop", "cf1", at=t_fault, magnitude=0.6))
    r.run_for(1.5)
    t_low = r.monitor.first("battery_low", "cf1")
    assert t_low - t_fault < 1.5
    assert ("cf1", "battery") in r.unavailable
    r.run_until(lambda fl: fl.states[0] == State.IDLE, 25)
    assert f.states[0] == State.IDLE
    r.run_for(0.3)
    assert np.linalg.norm(r.world.positions[0, :2] - [0.8, 0.8]) < 0.15, r.world.positions[0]
    assert r.world.positions[0, 2] < 0.03
    assert "battery_land" in r.monitor.kinds("cf1")
    _others_hold(r, 0)
    _safe(r)
    with pytest.raises(ValueError):  # nothing new for it: a goto is refused while it is idle
        f.goto(0, np.array([2.0, 2.0, 0.5]))


def test_batteries_low_together_fire_one_a_tick_and_all_land(rig):
    """Drones flown together run low together: each low-battery landing is planned in a tick of its
    own (a plan takes ~2-5 ms; three in one tick were a missed 100 Hz deadline), and every one lands."""
    r = rig()
    r.hover_all()
    t_fault = r.t
    for name in r.fleet.names:
        r.world.inject(FaultSpec("battery_drop", name, at=t_fault, magnitude=0.6))
    r.run_for(1.5)
    fired = sorted(r.monitor.first("battery_low", name) for name in r.fleet.names)
    dt = r.fleet.dt
    assert all(b - a > 0.5 * dt for a, b in zip(fired, fired[1:])), fired  # never two in one tick
    assert fired[-1] - fired[0] < 2.5 * dt, fired  # the next ones in the next ticks
    r.run_until(lambda fl: all(s == State.IDLE for s in fl.states), 30)
    assert all(s == State.IDLE for s in r.fleet.states)
    _safe(r)


def test_critical_battery_lands_where_it_is(rig):
    r = rig()
    r.hover_all()
    r.fleet.goto(2, np.array([2.8, 2.8, 0.6]))
    r.run_until(lambda fl: fl.states[2] == State.HOVERING, 15)
    p0 = r.world.positions[2].copy()
    r.world.inject(FaultSpec("battery_drop", "cf3", at=r.t, magnitude=0.9))
    r.run_until(lambda fl: fl.states[2] == State.IDLE, 10)
    assert "battery_critical" in r.monitor.kinds("cf3")
    assert r.monitor.first("battery_critical", "cf3") - r.monitor.first("battery_low", "cf3") < 0.5
    assert r.fleet.states[2] == State.IDLE
    assert np.linalg.norm(r.world.positions[2, :2] - p0[:2]) < 0.5  # did not fly home
    _others_hold(r, 2)
    _safe(r)


def test_geofence_refuses_a_path_through_an_obstacle_before_it_is_flown(rig):
    obstacle = {"min": [1.6, 1.6], "max": [2.4, 2.4]}
    r = rig(station_config(obstacles=[obstacle]))
    r.hover_all()
    f = r.fleet
    start = f.estimate.position[0].copy()  # a path planned elsewhere (straight) that cuts the obstacle
    with pytest.raises(UserError, match=r"cf1: path refused: it leaves the geofence at \[1\.4"):
        f.fly_path(0, np.array([start, [3.0, 3.0, 0.5]]))
    assert f.states[0] == State.HOVERING and f.tasks[0] == ""  # never accepted, never flown
    track = []
    f.listeners.append(lambda fl: track.append(r.world.positions[0].copy()))
    r.run_for(2.0)
    pts = np.array(track)
    assert np.linalg.norm(pts[-1] - pts[0]) < 0.1  # still holding where it was
    with pytest.raises(UserError, match=r"goto \[1\.0, 1\.0, 2\.95\] refused: it leaves the geofence"):
        r.station.drone_command("cf1", msg.Command(action="goto", position=[1.0, 1.0, 2.95]))  # above 2.8 m


def test_geofence_pushed_outside_returns_inside(rig):
    r = rig(station_config(n=2, starts=[[3.55, 1.0, 0.0], [1.0, 1.0, 0.0]]), SafetyConfig())
    r.hover_all()
    margin = SafetyConfig().geofence.margin
    r.world.inject(FaultSpec("gust", "cf1", at=r.t, duration=2.5, magnitude=11.0, direction=(1.0, 0.0, 0.0)))
    xs = []
    r.fleet.listeners.append(lambda fl: xs.append(r.world.positions[0, 0]))
    r.run_for(2.5)
    assert "geofence" in r.monitor.kinds("cf1")
    r.run_until(lambda fl: "geofence_clear" in r.monitor.kinds("cf1"), 10)
    assert "geofence_clear" in r.monitor.kinds("cf1")
    assert max(xs) < 4.0 - 0.05, max(xs)  # never reached the wall
    assert r.world.positions[0, 0] <= 4.0 - margin + 0.02
    _safe(r)


def test_motor_failure_stops_that_drone_and_reassigns_it(rig):
    r = rig()
    r.hover_all()
    t_fault = r.t + 0.2
    r.world.inject(FaultSpec("motor_failure", "cf3", at=t_fault, magnitude=1.0, motor=2))
    r.run_for(1.5)
    # the firmware reports the fault (the fleet stops it) or the crash failsafe sees it first
    t_det = min(r.monitor.first(k, "cf3") for k in ("motor_fault", "crash_detected") if k in r.monitor.kinds("cf3"))
    assert t_det - t_fault < 0.3
    assert r.fleet.states[2] == State.EMERGENCY
    assert ("cf3", "emergency") in r.unavailable or ("cf3", "crash") in r.unavailable
    assert np.all(r.world.motor_pwm[2] == 0)
    assert not r.monitor.uncommanded
    _others_hold(r, 2)
    assert not [a for a in r.sim_events("crash") if a.drone != "cf3"]
    assert r.monitor.min_sep > 0.3


def test_unreported_fall_is_detected_and_motors_stopped(rig):
    """Motors stop without the firmware saying why (brown-out): the estimate shows the fall."""
    r = rig()
    r.hover_all()
    t0 = r.t
    r.world.send_stop_setpoint(1)  # behind the station's back
    r.run_for(0.6)
    t_det = r.monitor.first("crash_detected", "cf2")
    assert t_det - t0 < 0.25
    assert r.fleet.states[1] == State.EMERGENCY and ("cf2", "emergency") in r.unavailable
    _others_hold(r, 1)
    assert not r.monitor.uncommanded


def test_tumble_seen_by_mocap_is_detected(rig):
    """Mocap shows the body upside down while the firmware reports nothing."""
    r = rig()
    r.hover_all()
    src = r.fleet.pose_source
    flip = {"on": False}

    class Flipped:
        def latest(self):
            poses = dict(src.latest())
            if flip["on"] and "cf1" in poses:
                from dataclasses import replace
                poses["cf1"] = replace(poses["cf1"], quaternion=np.array([0.8, 0.0, 0.0, 0.6]))
            return poses

        def close(self):
            src.close()

    r.fleet.pose_source = Flipped()
    r.run_for(0.2)
    assert "crash_detected" not in r.monitor.kinds("cf1")
    flip["on"] = True
    t0 = r.t
    r.run_for(0.2)
    assert r.monitor.first("crash_detected", "cf1") - t0 < 0.07
    assert r.fleet.states[0] == State.EMERGENCY


def test_link_loss_reported_reassigned_and_no_stale_commands(rig):
    r = rig()
    r.hover_all()
    f = r.fleet
    f.goto(0, np.array([0.8, 2.5, 0.6]))
    r.run_for(0.3)
    r.world.inject(FaultSpec("link_loss", "cf1", at=r.t, duration=3.0))
    r.run_for(0.1)
    assert f.states[0] == State.LOST
    assert "link_report" in r.monitor.kinds("cf1") and ("cf1", "link_lost") in r.unavailable
    r.run_until(lambda fl: fl.states[0] != State.LOST, 5)
    assert f.states[0] == State.IDLE  # back, idle: the old goto is not resumed
    assert "link_restored" in r.monitor.kinds("cf1")
    r.run_for(1.0)
    assert f.states[0] == State.IDLE and r.fleet.controller.kind[0] == 0
    assert np.linalg.norm(r.world.positions[0, :2] - [0.8, 2.5]) > 0.3 or r.world.positions[0, 2] < 0.05
    _others_hold(r, 0)
    assert not [a for a in r.sim_events("crash") if a.drone != "cf1"]


def test_short_link_loss_in_flight_is_landed_under_control(rig):
    r = rig()
    r.hover_all()
    r.world.inject(FaultSpec("link_loss", "cf2", at=r.t, duration=1.0))
    r.run_for(0.2)
    assert r.fleet.states[1] == State.LOST
    r.run_until(lambda fl: fl.states[1] != State.LOST, 3)
    assert r.fleet.states[1] == State.LANDING  # a fresh landing, not the old hold
    r.run_until(lambda fl: fl.states[1] == State.IDLE, 8)
    r.run_for(0.3)
    assert r.fleet.states[1] == State.IDLE and r.world.positions[1, 2] < 0.03
    assert not r.sim_events("crash")
    _others_hold(r, 1)
    _safe(r)
