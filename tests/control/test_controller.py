"""FleetController semantics by hand: hold, yaw rotation, idle/blind, run-time gains, anti-windup, paths."""
import dataclasses
import math

import numpy as np
import pytest

from groundstation.control.config import ControlConfig, DroneGains, G
from groundstation.control.controller import FleetController
from groundstation.control.estimator import Estimate


def _est(pos, vel=None, yaw=None, valid=None):
    pos = np.atleast_2d(np.asarray(pos, float))
    n = len(pos)
    return Estimate(0.0, pos, np.zeros((n, 3)) if vel is None else np.atleast_2d(vel), np.zeros(n) if yaw is None
                    else np.asarray(yaw, float), np.ones(n, bool) if valid is None else np.asarray(valid), np.zeros(n))


def test_hold_offset_gives_forward_pitch_by_hand():
    cfg = ControlConfig(avoidance=False)
    ctl = FleetController(1, cfg)
    ctl.set_hold(0, [1.1, 0.0, 1.0], 0.0)
    cmd = ctl.step(0.01, _est([1.0, 0.0, 1.0]), np.array([True]))
    v = cfg.pos_kp_xy * 0.1  # 0.2 m/s towards the hold point
    a = cfg.vel_kp_xy * v + cfg.vel_ki_xy * v * 0.01  # PI, first tick
    assert cmd.velocity_setpoint[0] == pytest.approx([v, 0, 0])
    assert cmd.pitch[0] == pytest.approx(math.atan(a / G)) and cmd.roll[0] == pytest.approx(0.0)
    assert cmd.thrust[0] == pytest.approx(cfg.total_mass * G / math.cos(cmd.pitch[0]))
    assert cmd.cross_track_error[0] == pytest.approx(0.1) and cmd.position_setpoint[0] == pytest.approx([1.1, 0, 1])


def test_yaw_rotation_eq14_in_the_loop():
    ctl = FleetController(1, ControlConfig(avoidance=False))
    ctl.set_hold(0, [1.1, 0.0, 1.0], math.pi / 2)
    cmd = ctl.step(0.01, _est([1.0, 0.0, 1.0], yaw=[math.pi / 2]), np.array([True]))
    # nose along +y: the world +x command is body -y, reached by a positive roll
    assert cmd.roll[0] > 0.05 and cmd.pitch[0] == pytest.approx(0.0, abs=1e-12) and cmd.yaw_rate[0] == 0.0
    ctl.set_hold(0, [1.1, 0.0, 1.0], 0.0)
    cmd = ctl.step(0.01, _est([1.1, 0.0, 1.0], yaw=[0.3]), np.array([True]))
    assert cmd.yaw_rate[0] == pytest.approx(-0.3 * ControlConfig().yaw_kp)


def test_idle_inactive_and_blind():
    cfg = ControlConfig()
    ctl = FleetController(3, cfg)
    ctl.set_hold(1, [0, 0, 1.0])
    ctl.set_hold(2, [0, 0, 1.0])
    pos = [[0, 0, 0.5], [0, 0, 0.5], [0, 0, 0.5]]
    cmd = ctl.step(0.01, _est(pos, valid=[True, True, False]), np.array([True, False, True]))
    assert cmd.thrust.tolist()[:2] == [0.0, 0.0]  # idle, inactive
    assert cmd.thrust[2] == pytest.approx(cfg.total_mass * G) and cmd.roll[2] == 0 == cmd.pitch[2]  # blind: level
    assert not cmd.velocity_setpoint.any()


def test_gains_change_at_run_time():
    ctl = FleetController(2, ControlConfig(avoidance=False), [DroneGains(), DroneGains(mass=0.04)])
    for i in range(2):
        ctl.set_hold(i, [1.1, 3.0 * i, 1.0], 0.0)
    est = _est([[1.0, 0, 1.0], [1.0, 3.0, 1.0]])
    c0 = ctl.step(0.01, est, np.ones(2, bool))
    assert c0.thrust[1] / c0.thrust[0] == pytest.approx(0.04 / 0.032)
    ctl.set_gains(0, DroneGains(vel_kp_xy=12.0))
    c1 = ctl.step(0.01, est, np.ones(2, bool))
    assert math.tan(c1.pitch[0]) > 1.9 * math.tan(c0.pitch[0]) and c1.pitch[1] == pytest.approx(c0.pitch[1], rel=0.01)
    assert ctl.gains(0).vel_kp_xy == 12.0 and ctl.gains(0).mass == pytest.approx(0.032)


def test_anti_windup_integrators_bounded_and_frozen_when_saturated():
    cfg = ControlConfig(avoidance=False, vel_ki_xy=5.0)
    ctl = FleetController(1, cfg)
    ctl.set_hold(0, [5.0, 0, 1.0], 0.0)
    est = _est([0.0, 0, 1.0])  # 5 m away: speed and tilt limits saturate
    for _ in range(500):
        cmd = ctl.step(0.01, est, np.array([True]))
    assert math.hypot(cmd.roll[0], cmd.pitch[0]) == pytest.approx(cfg.max_tilt)
    assert abs(ctl.i_vel[0, 0]) <= cfg.vel_i_limit_xy + 1e-12
    # integrated on the first tick only (saturation is known from the tick after): frozen since
    assert ctl.i_vel[0, 0] == pytest.approx(cfg.vel_ki_xy * cfg.max_speed * 0.01)
    assert np.hypot(*cmd.velocity_setpoint[0, :2]) == pytest.approx(cfg.max_speed)


def test_position_mode_is_tilt_equals_velocity():
    cfg = dataclasses.replace(ControlConfig(avoidance=False), mode="position")
    ctl = FleetController(1, cfg)
    ctl.set_hold(0, [1.01, 0.0, 1.0], 0.0)
    cmd = ctl.step(0.01, _est([1.0, 0.0, 1.0]), np.array([True]))
    v = cfg.tilt_kp_xy * 0.01 + cfg.tilt_ki_xy * 0.01 * 0.01  # position mode uses the tilt_* xy gains
    assert cmd.pitch[0] == pytest.approx(math.atan(v / cfg.tilt_speed_tau / G))


def test_path_following_to_done():
    ctl = FleetController(1, ControlConfig())
    w = np.array([[0.0, 0, 1], [1.0, 0, 1], [2.0, 0, 1]])
    ctl.set_path(0, w, np.array([0.3, 0.3]))
    cmd = ctl.step(0.01, _est([0.5, 0.05, 1.0]), np.array([True]))
    assert cmd.cross_track_error[0] == pytest.approx(0.05) and not ctl.path_done()[0]
    assert cmd.velocity_setpoint[0, 0] == pytest.approx(0.3) and cmd.velocity_setpoint[0, 1] < 0
    ctl.step(0.01, _est([1.97, 0.15, 1.0]), np.array([True]))  # inside c_error of the end plane
    assert not ctl.path_done()[0] and ctl.kind[0] == 1  # switched to hold, still settling
    ctl.step(0.01, _est([1.99, 0.0, 1.0]), np.array([True]))
    assert ctl.path_done()[0] and ctl.hold_pos[0] == pytest.approx([2, 0, 1])
    ctl.set_path(0, w, None)  # curvature profile: straight line -> v_max
    assert ctl.path_speeds(0) == pytest.approx(np.full(2, ControlConfig().profile.v_max))
    with pytest.raises(ValueError):
        ctl.set_path(0, np.array([[0, 0, np.nan], [1, 0, 1]]))


def test_scalar_active_and_estimate_fields_broadcast():
    """The compiled tick reads its arrays unchecked: a scalar `active` or pose age is broadcast
    over the fleet (as numpy would), arrays of the wrong length are refused."""
    ctl = FleetController(3, ControlConfig())
    for i in range(3):
        ctl.set_hold(i, [float(i), 0.0, 1.0], 0.0)
    other = FleetController(3, ControlConfig())
    for i in range(3):
        other.set_hold(i, [float(i), 0.0, 1.0], 0.0)
    pos = [[0.1, 0, 1.0], [1.0, 0.2, 1.0], [2.0, 0, 0.9]]
    a = ctl.step(0.01, _est(pos), True)
    e = _est(pos)
    e.pose_age = 0.0
    b = other.step(0.01, e, np.ones(3, bool))
    assert a.thrust == pytest.approx(b.thrust) and a.velocity_setpoint == pytest.approx(b.velocity_setpoint)
    with pytest.raises(ValueError):
        ctl.step(0.01, _est(pos), np.ones(2, bool))
