"""Rigid-body model (report eq. 6-13): hover thrust, free fall, energy, sign conventions."""
from __future__ import annotations

import numpy as np
import pytest

from sim.dynamics import NX, derivatives_np, open_loop, rk4_step_np, rotor_force_np
from sim.params import P_DRAG_ON, QuadParams
from tests.sim.helpers import hold_position, make_world, run


def _state(z=1.0, rotor=0.0, omega=(0.0, 0.0, 0.0), q=(0.0, 0.0, 0.0, 1.0)):
    s = np.zeros(NX)
    s[2] = z
    s[6:10] = q
    s[10:13] = omega
    s[13:17] = rotor
    return s


def test_hover_pwm_matches_published_crazyflie_figures():
    # published hover thrust of the Förster curve: ~38,200 at 29 g, ~36,300 at 27 g
    assert QuadParams().hover_pwm() == pytest.approx(38200, rel=0.005)
    assert QuadParams(base_mass=0.027).hover_pwm() == pytest.approx(36300, rel=0.005)
    assert QuadParams(extra_mass=0.005).hover_pwm() == pytest.approx(42700, rel=0.005)


@pytest.mark.parametrize("base_mass,published", [(0.029, 38200), (0.027, 36300)])
def test_firmware_hovers_at_the_thrust_that_balances_the_weight(base_mass, published):
    from sim.config import SimConfig
    from sim.params import QuadParams as Q
    from sim.world import SimWorld

    w = SimWorld(["cf1"], np.array([[0.0, 0.0, 0.0]]), SimConfig(seed=2), params=Q(base_mass=base_mass))
    hold_position(w, np.array([[0.0, 0.0, 1.0]]), 6.0)
    pwm = []
    run(w, 1.0, lambda w_: (w_.send_position_setpoint(0, 0.0, 0.0, 1.0, 0.0), pwm.append(w_.motor_pwm.mean())))
    # the firmware's z PI (kp 2, ki 0.5) still unwinds its take-off overshoot slowly (tau ~ 4 s)
    assert abs(w.positions[0, 2] - 1.0) < 0.06 and abs(w.velocities[0, 2]) < 0.03
    assert np.mean(pwm) == pytest.approx(published, rel=0.01)
    # and the thrust it holds is the weight: F(pwm) * 4 = m g
    f = 4 * rotor_force_np(np.array([w.rotor_speeds[0].mean()]), w.prm)[0]
    assert f == pytest.approx(w.params.mass * w.params.g, rel=0.01)


def test_free_fall_without_thrust():
    w = make_world(1, z0=3.0)
    traj = run(w, 0.5)  # no setpoint ever: motors off
    t = 0.5
    assert traj[-1][0, 2] == pytest.approx(3.0 - 0.5 * 9.81 * t * t, abs=1e-9)
    assert w.velocities[0, 2] == pytest.approx(-9.81 * t, abs=1e-9)
    assert np.allclose(w.positions[0, :2], 0.0) and np.allclose(w.omegas, 0.0)


def test_energy_balance_with_drag_off():
    p = QuadParams(drag=False)
    prm = p.as_array()
    w_hover = (p.hover_pwm() * prm[14] + prm[15]) * 1.05  # 5 % above hover speed, rotors at steady state
    wt = np.full(4, w_hover)
    s0 = _state(z=0.5, rotor=w_hover)
    out = open_loop(s0, wt, np.ones(4), np.zeros(3), prm, 1e-3, 2000)
    thrust = 4 * rotor_force_np(np.array([w_hover]), prm)[0]
    m, g = p.mass, p.g
    e = 0.5 * m * (out[:, 3:6] ** 2).sum(1) + m * g * out[:, 2]
    work = thrust * (out[:, 2] - out[0, 2])  # level attitude: thrust is vertical
    assert e[-1] - e[0] > 0.01  # it climbed
    assert np.max(np.abs((e - e[0]) - work)) < 1e-9 * (e[-1] - e[0]) + 1e-12

    # torque-free tumbling body (motors off): kinetic energy and |q| conserved
    s1 = _state(z=10.0, omega=(3.0, -2.0, 5.0))
    out = open_loop(s1, np.zeros(4), np.ones(4), np.zeros(3), prm, 1e-3, 1000)
    inertia = np.array([p.ixx, p.iyy, p.izz])
    e_rot = 0.5 * (inertia * out[:, 10:13] ** 2).sum(1)
    assert np.max(np.abs(e_rot - e_rot[0])) < 1e-9 * e_rot[0]
    assert np.allclose(np.linalg.norm(out[:, 6:10], axis=1), 1.0, atol=1e-12)

    # with drag on, the same climb ends with less energy than the thrust put in
    prm_d = QuadParams(drag=True).as_array()
    out = open_loop(s0, wt, np.ones(4), np.zeros(3), prm_d, 1e-3, 2000)
    e = 0.5 * m * (out[:, 3:6] ** 2).sum(1) + m * g * out[:, 2]
    assert e[-1] - e[0] < thrust * (out[-1, 2] - out[0, 2]) - 1e-6


def test_numba_kernel_matches_numpy_model():
    rng = np.random.default_rng(0)
    prm = QuadParams().as_array()
    n = 6
    x = np.zeros((n, NX))
    x[:, 0:6] = rng.normal(size=(n, 6))
    q = rng.normal(size=(n, 4))
    x[:, 6:10] = q / np.linalg.norm(q, axis=1, keepdims=True)
    x[:, 10:13] = rng.normal(size=(n, 3)) * 3
    x[:, 13:17] = rng.uniform(0, 2800, size=(n, 4))
    wt = rng.uniform(0, 2800, size=(n, 4))
    health = rng.uniform(0.5, 1, size=(n, 4))
    wind = rng.normal(size=(n, 3))
    ref = rk4_step_np(x, 1e-3, wt, health, wind, prm)
    for i in range(n):
        got = open_loop(x[i], wt[i], health[i], wind[i], prm, 1e-3, 1)[1]
        assert np.allclose(got, ref[i], rtol=1e-11, atol=1e-12)
    d = derivatives_np(x, wt, health, wind, prm)
    assert d.shape == (n, NX) and np.all(np.isfinite(d))
    assert prm[P_DRAG_ON] == 1.0


def test_rotor_torques_have_crazyflie_signs():
    p = QuadParams(drag=False)
    prm = p.as_array()
    base = p.hover_pwm() * prm[14] + prm[15]
    d = np.zeros((1, NX))
    d[0, 9] = 1.0

    def domega(delta):
        x = d.copy()
        x[0, 13:17] = base + np.asarray(delta)
        return derivatives_np(x, x[:, 13:17], np.ones((1, 4)), np.zeros((1, 3)), prm)[0, 10:13]

    assert domega([0, 0, 50, 50])[0] > 0  # left motors (M3, M4) faster: roll right-wing-down (+x)
    assert domega([0, 50, 50, 0])[1] > 0  # back motors (M2, M3) faster: pitch nose down (+y)
    assert domega([50, 0, 50, 0])[2] > 0  # CW rotors M1, M3 faster: body yaws CCW


def test_roll_and_pitch_steps_move_the_cflib_way():
    """cflib: positive roll moves -y (right), positive pitch moves +x (forward)."""
    for roll, pitch, axis, sign in ((5.0, 0.0, 1, -1), (0.0, 5.0, 0, +1), (-5.0, 0.0, 1, +1)):
        w = make_world(1)
        hold_position(w, np.array([[0.0, 0.0, 1.0]]), 4.0)
        start = w.positions[0]
        hover = int(round(w.motor_pwm[0].mean()))
        w.send_setpoint(0, 0, 0, 0, 0)  # unlock the RPYT path
        run(w, 1.0, lambda w_: w_.send_setpoint(0, roll, pitch, 0.0, int(hover * 1.005)))
        moved = w.positions[0] - start
        assert sign * moved[axis] > 0.05, (roll, pitch, moved)
        assert abs(moved[1 - axis]) < 0.3 * abs(moved[axis])
        tilt = np.degrees(w.euler[0])
        assert sign * (tilt[0] if axis == 1 else tilt[1]) * (-1 if axis == 1 else 1) > 3.0


def test_yaw_rate_sign_cflib_is_clockwise():
    w = make_world(1)
    hold_position(w, np.array([[0.0, 0.0, 1.0]]), 3.0)
    hover = int(round(w.motor_pwm[0].mean()))
    w.send_setpoint(0, 0, 0, 0, 0)
    run(w, 1.0, lambda w_: w_.send_setpoint(0, 0.0, 0.0, 30.0, hover))
    assert np.degrees(w.yaws[0]) < -15  # cflib positive yaw rate = clockwise = yaw decreasing


def test_quaternion_rotation_is_eq10_zyx_euler():
    from sim.dynamics import quat_to_euler, quat_to_rotation

    rng = np.random.default_rng(3)
    for phi, theta, psi in rng.uniform([-1.5, -1.4, -3.1], [1.5, 1.4, 3.1], (20, 3)):
        c, s = np.cos, np.sin
        r10 = np.array([  # eq. 10
            [c(theta) * c(psi), s(phi) * s(theta) * c(psi) - c(phi) * s(psi), c(phi) * s(theta) * c(psi) + s(phi) * s(psi)],
            [c(theta) * s(psi), s(phi) * s(theta) * s(psi) + c(phi) * c(psi), c(phi) * s(theta) * s(psi) - s(phi) * c(psi)],
            [-s(theta), s(phi) * c(theta), c(phi) * c(theta)]])
        # q = q_z(psi) q_y(theta) q_x(phi), (x, y, z, w)
        cr, sr, cp, sp, cy, sy = c(phi / 2), s(phi / 2), c(theta / 2), s(theta / 2), c(psi / 2), s(psi / 2)
        q = np.array([[sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                       cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy]])
        assert np.allclose(quat_to_rotation(q)[0], r10, atol=1e-12)
        assert np.allclose(quat_to_euler(q)[0], [phi, theta, psi], atol=1e-9)
