"""Firmware model: thrust lock, watchdog, onboard controllers, crashes, determinism."""
from __future__ import annotations

import numpy as np

from tests.sim.helpers import hold_position, kinds, make_world, run


def _hover_then_attitude(w, hover_s=3.0):
    hold_position(w, np.array([[0.0, 0.0, 1.0]] * w.n), hover_s)
    return int(round(w.motor_pwm[0].mean()))


def test_thrust_lock_refuses_thrust_before_the_zero_setpoint():
    w = make_world(1)
    run(w, 1.0, lambda w_: w_.send_setpoint(0, 0.0, 0.0, 0.0, 45000))
    assert w.positions[0, 2] == 0.0 and np.all(w.motor_pwm == 0)
    assert w.onboard_state(0) == "locked"
    ev = w.drain_events()
    assert kinds(ev) == ["thrust_refused"]  # reported once, not every packet
    w.send_setpoint(0, 0.0, 0.0, 0.0, 0)
    assert w.onboard_state(0) == "ready" and kinds(w.drain_events()) == ["thrust_unlocked"]
    run(w, 1.0, lambda w_: w_.send_setpoint(0, 0.0, 0.0, 0.0, 45000))
    assert w.positions[0, 2] > 0.3 and w.onboard_state(0) == "flying"
    # thrust below 1000 counts as zero, above 60000 is capped
    w2 = make_world(1)
    w2.send_setpoint(0, 0, 0, 0, 0)
    run(w2, 0.5, lambda w_: w_.send_setpoint(0, 0.0, 0.0, 0.0, 900))
    assert np.all(w2.motor_pwm == 0) and w2.positions[0, 2] == 0.0
    run(w2, 0.05, lambda w_: w_.send_setpoint(0, 0.0, 0.0, 0.0, 65535))
    assert w2.motor_pwm.max() <= 60000 + 1e-6


def test_watchdog_levels_then_cuts_motors_and_locks():
    w = make_world(1)
    hover = _hover_then_attitude(w)
    w.send_setpoint(0, 0, 0, 0, 0)
    run(w, 0.5, lambda w_: w_.send_setpoint(0, 8.0, 0.0, 0.0, hover))  # tilted when the stream stops
    w.drain_events()
    t_last = w.t - 0.01
    run(w, 0.4)
    assert w.onboard_state(0) == "flying" and abs(np.degrees(w.euler[0, 0])) > 5
    run(w, 0.3)
    assert w.onboard_state(0) == "watchdog_level"
    run(w, 0.4)
    assert abs(np.degrees(w.euler[0, 0])) < 1.0  # levelled out
    run(w, 1.0)
    assert w.onboard_state(0) == "watchdog_cut" and np.all(w.motor_pwm == 0)
    ev = w.drain_events()
    assert kinds(ev) == ["watchdog_level", "watchdog_cut"]
    assert abs(ev[0].t - t_last - 0.5) < 0.005 and abs(ev[1].t - t_last - 2.0) < 0.005
    run(w, 1.0)
    assert w.positions[0, 2] == 0.0  # fell (from < 1 m: may or may not count as a crash)
    # locked: thrust refused, even a generic setpoint is refused, until a zero-thrust packet
    crashed = w.crashed[0]
    run(w, 0.5, lambda w_: (w_.send_setpoint(0, 0, 0, 0, 45000), w_.send_position_setpoint(0, 0, 0, 1, 0)))
    assert np.all(w.motor_pwm == 0)
    if not crashed:
        w.send_setpoint(0, 0, 0, 0, 0)
        assert w.onboard_state(0) == "ready"
        run(w, 1.0, lambda w_: w_.send_setpoint(0, 0.0, 0.0, 0.0, 45000))
        assert w.positions[0, 2] > 0.2


def test_notify_setpoint_stop_stops_without_watchdog_events():
    w = make_world(1)
    hold_position(w, np.array([[0.0, 0.0, 0.05]]), 2.0)
    w.drain_events()
    w.send_notify_setpoint_stop(0)
    run(w, 3.0)
    assert kinds(w.drain_events()) == ["setpoint_stop"]
    assert w.onboard_state(0) == "locked" and np.all(w.motor_pwm == 0)


def test_stop_setpoint_cuts_motors_and_relocks():
    w = make_world(1)
    hold_position(w, np.array([[0.0, 0.0, 0.3]]), 3.0)
    w.send_stop_setpoint(0)
    run(w, 0.02)
    assert np.all(w.motor_pwm == 0) and w.onboard_state(0) == "locked"


def test_floor_crash_is_reported_and_motors_stop():
    w = make_world(1)
    _hover_then_attitude(w)
    w.send_setpoint(0, 0, 0, 0, 0)
    run(w, 1.0, lambda w_: w_.send_setpoint(0, 0.0, 0.0, 0.0, 0))  # thrust 0 from ~1 m
    ev = [e for e in w.drain_events() if e.kind == "crash"]
    assert len(ev) == 1 and "floor" in ev[0].text
    assert w.crashed[0] and w.onboard_state(0) == "crashed" and w.positions[0, 2] == 0.0
    run(w, 0.5, lambda w_: w_.send_setpoint(0, 0.0, 0.0, 0.0, 50000))
    assert np.all(w.motor_pwm == 0) and w.positions[0, 2] == 0.0  # a crashed drone stays down


def test_soft_landing_is_not_a_crash():
    w = make_world(1)
    hold_position(w, np.array([[0.0, 0.0, 0.5]]), 4.0)
    hold_position(w, np.array([[0.0, 0.0, -0.05]]), 4.0, ramp=3.0)
    assert not w.crashed[0] and w.positions[0, 2] == 0.0
    assert "crash" not in kinds(w.drain_events())


def test_drone_drone_collision_is_a_crash_for_both():
    w = make_world(2, spacing=1.0)
    hold_position(w, np.array([[0.5, 0.0, 1.0], [0.5, 0.0, 1.0]]), 4.0)
    ev = [e for e in w.drain_events() if e.kind == "crash"]
    assert sorted(e.drone for e in ev) == ["cf1", "cf2"]
    assert all("collided" in e.text for e in ev) and w.crashed.all()


def test_onboard_position_velocity_and_hover_setpoints_reach_their_targets():
    w = make_world(3, spacing=2.0)
    hold_position(w, np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 1.0], [4.0, 0.0, 0.7]]), 4.0)
    target = np.array([1.0, 0.5, 1.2])
    vx = []

    def tick(w_):
        w_.send_position_setpoint(0, *target, 90.0)
        w_.send_velocity_world_setpoint(1, 0.3, 0.0, 0.0, 0.0)
        w_.send_hover_setpoint(2, 0.0, 0.0, 0.0, 0.7)
        vx.append(w_.velocities[1, 0])

    run(w, 8.0, tick)
    assert np.linalg.norm(w.positions[0] - target) < 0.06
    assert abs(np.degrees(w.yaws[0]) - 90.0) < 2.0
    assert abs(np.mean(vx[-200:]) - 0.3) < 0.03 and abs(w.positions[1, 2] - 1.0) < 0.1
    assert abs(w.positions[2, 2] - 0.7) < 0.05 and np.linalg.norm(w.positions[2, :2] - [4.0, 0.0]) < 0.05
    assert not w.crashed.any()


def test_generic_commander_yaw_rate_is_counter_clockwise():
    # unlike send_setpoint's (CW), the velocity-world and hover yaw rates turn CCW (protocol > 8)
    w = make_world(2, spacing=1.0)
    hold_position(w, np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]]), 3.0)
    run(w, 1.0, lambda w_: (w_.send_velocity_world_setpoint(0, 0.0, 0.0, 0.0, 30.0),
                            w_.send_hover_setpoint(1, 0.0, 0.0, 30.0, 1.0)))
    assert np.all(np.degrees(w.yaws) > 15)


def test_onboard_estimate_follows_extpose_and_drifts_without_it():
    w = make_world(1, mocap_noise=0.0)
    hold_position(w, np.array([[0.0, 0.0, 1.0]]), 3.0)
    assert np.linalg.norm(w.estimates[0] - w.positions[0]) < 0.01  # self-fed truth before extpose
    offset = np.array([0.3, 0.0, 0.0])  # a mocap frame shifted by 30 cm: the drone follows the frame

    def tick(w_):
        p = w_.positions[0] + offset
        w_.send_extpose(0, *p, 0, 0, 0, 1)
        w_.send_position_setpoint(0, 0.0, 0.0, 1.0, 0.0)

    run(w, 4.0, tick)
    assert abs(w.positions[0, 0] + 0.3) < 0.05
    drift0 = np.linalg.norm(w.estimates[0] - w.positions[0] - offset)
    run(w, 3.0, lambda w_: w_.send_position_setpoint(0, 0.0, 0.0, 1.0, 0.0))  # extpose stops
    drift = np.linalg.norm(w.estimates[0] - (w.positions[0] + offset))
    assert drift0 < 0.02 and drift > drift0


def test_same_seed_same_trajectory_bit_for_bit():
    def flight(seed):
        w = make_world(3, seed=seed, mocap_noise=0.002, physics_rate=1000)
        from sim.mocap import SimMocap
        mc = SimMocap(w)
        rng = np.random.default_rng(7)
        cmds = rng.normal(0, 0.2, (300, 3, 2))
        log = []
        for k in range(300):
            for i in range(3):
                w.send_position_setpoint(i, i + cmds[k, i, 0], cmds[k, i, 1], 1.0, 0.0)
            w.advance(w.t + 0.01)
            poses = mc.latest()
            log.append(np.concatenate([w.x.ravel(), poses["cf2"].position]))
        return np.array(log)

    a, b, c = flight(5), flight(5), flight(6)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_physics_rate_is_configurable():
    for rate in (500, 750, 2000):
        w = make_world(1, physics_rate=rate)
        hold_position(w, np.array([[0.0, 0.0, 0.5]]), 4.0)
        assert abs(w.positions[0, 2] - 0.5) < 0.08 and w.k == 4 * rate
