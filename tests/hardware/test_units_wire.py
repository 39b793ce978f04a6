"""SI -> cflib conversions against hand-computed values, down to the bytes on the wire."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from drivers import units


def test_degrees_and_yaw_rate_sign():
    r, p, yr, _ = units.attitude_to_cflib(0.1, -0.2, 1.0, 0.0)
    assert r == pytest.approx(5.729578, abs=1e-6)
    assert p == pytest.approx(-11.459156, abs=1e-6)
    assert yr == pytest.approx(-57.295780, abs=1e-6)  # CCW rad/s -> cflib's clockwise-positive deg/s
    assert units.yaw_to_cflib(math.pi / 2) == pytest.approx(90.0)
    assert units.yaw_rate_to_cflib_world(-0.5) == pytest.approx(-28.647890, abs=1e-6)


def test_pwm_thrust_hand_computed():
    # PWM 40000: F = 2.130295e-11*1.6e9 + 1.032633e-6*4e4 + 5.48456e-4 = 0.075938496 N per motor
    assert float(units.pwm_to_thrust(40000)) == pytest.approx(4 * 0.075938496, rel=1e-9)
    # hover of 0.029 kg: 0.284490 N -> 0.0711225 N per motor ->
    # PWM = (-b + sqrt(b^2 + 4a(F - c))) / 2a = 38215.5 (by hand)
    assert float(units.thrust_to_pwm(0.029 * 9.81)) == pytest.approx(38215.5, abs=0.5)
    assert units.attitude_to_cflib(0, 0, 0, 0.029 * 9.81)[3] == 38216
    assert units.attitude_to_cflib(0, 0, 0, 0.0)[3] == 0  # below 1000 counts as 0
    assert float(units.thrust_to_pwm(10.0)) == 60000  # firmware cap


def test_driver_puts_the_right_bytes_on_the_wire(capture):
    """CrazyflieDriver.send_attitude -> cflib commander -> packet: roll, -pitch, yawrate, thrust."""
    from cflib.crazyflie.commander import Commander

    cap = capture()
    Commander(cap).send_setpoint(*units.attitude_to_cflib(0.1, 0.2, 0.3, 0.3))
    roll, pitch_wire, yawrate, thrust = struct.unpack("<fffH", cap.packets[0][1:])
    assert roll == pytest.approx(5.729578, abs=1e-5)
    assert pitch_wire == pytest.approx(-11.459156, abs=1e-5)
    assert yawrate == pytest.approx(-17.188734, abs=1e-5)
    assert thrust == int(round(float(units.thrust_to_pwm(0.3))))
    assert np.isclose(float(units.pwm_to_thrust(thrust)), 0.3, atol=2e-5)
