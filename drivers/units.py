"""SI <-> cflib unit conversion: the only place degrees and PWM appear.

Ground-station convention: world frame x, y, z-up (metres), ZYX Euler angles in radians,
right-handed, so a positive pitch tilts the thrust towards +x and a positive roll towards
-y; yaw rate positive counter-clockwise seen from above (rad/s); thrust is the collective
force in newtons.

cflib's `commander.send_setpoint(roll, pitch, yawrate, thrust)` takes degrees, degrees,
deg/s and a uint16 motor command. cflib itself sends `-pitch`, and the firmware's legacy
RPYT decoder negates the yaw rate and treats pitch as nose-up positive, so in cflib's own
argument convention: positive pitch moves the Crazyflie forward (+x), positive roll moves
it right (-y), positive yawrate turns it clockwise. Hence roll and pitch pass through in
degrees and the yaw rate changes sign.

Thrust: per-motor force F(PWM) = a PWM^2 + b PWM + c (Förster 2015, "System
Identification of the Crazyflie 2.0 Nano Quadrocopter", ETH Zürich), with the firmware's
cap at 60000 and anything below 1000 treated as zero.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

# Förster 2015, table "thrust vs PWM" (per motor, newtons).
THRUST_A = 2.130295e-11
THRUST_B = 1.032633e-6
THRUST_C = 5.48456e-4
PWM_MAX = 60000  # firmware caps the commanded thrust here
PWM_MIN_EFFECTIVE = 1000  # below this the firmware counts thrust as 0
UINT16_MAX = 65535


def pwm_to_thrust(pwm):
    """Collective thrust (N, four motors) for a per-motor PWM command (array or scalar)."""
    p = np.clip(np.asarray(pwm, dtype=float), 0.0, PWM_MAX)
    f = THRUST_A * p * p + THRUST_B * p + THRUST_C
    return np.where(p < PWM_MIN_EFFECTIVE, 0.0, 4.0 * f)


def thrust_to_pwm(thrust_n):
    """Per-motor PWM (float) giving collective thrust `thrust_n` newtons; inverse of pwm_to_thrust."""
    f = np.maximum(np.asarray(thrust_n, dtype=float), 0.0) / 4.0
    disc = THRUST_B * THRUST_B + 4.0 * THRUST_A * np.maximum(f - THRUST_C, 0.0)
    pwm = (-THRUST_B + np.sqrt(disc)) / (2.0 * THRUST_A)
    return np.clip(pwm, 0.0, PWM_MAX)


def attitude_to_cflib(roll: float, pitch: float, yaw_rate: float, thrust_n: float) -> tuple[float, float, float, int]:
    """SI attitude setpoint (rad, rad, rad/s, N) -> cflib send_setpoint arguments (deg, deg, deg/s, uint16)."""
    pwm = int(round(float(thrust_to_pwm(thrust_n))))
    if pwm < PWM_MIN_EFFECTIVE:
        pwm = 0
    return math.degrees(roll), math.degrees(pitch), -math.degrees(yaw_rate), pwm


def attitudes_to_cflib(attitude: np.ndarray) -> np.ndarray:
    """`attitude_to_cflib` for many drones: (k, 4) roll, pitch (rad), yaw rate (rad/s), thrust (N)
    -> (k, 4) roll, pitch (deg), yaw rate (deg/s, cflib's sign), PWM (whole numbers, as floats)."""
    a = np.asarray(attitude, dtype=float).reshape(-1, 4)
    out = np.empty((len(a), 4))
    _attitudes_to_cflib(a, out)  # one compiled call; the operations of thrust_to_pwm and np.degrees
    return out


_RAD2DEG = 180.0 / math.pi  # what np.degrees and math.degrees multiply by


@njit("void(float64[:, :], float64[:, :])", cache=True, error_model="numpy")
def _attitudes_to_cflib(a, out):
    """attitudes_to_cflib's arithmetic, row by row, in the same float operations and order as the
    array version it replaced (np.degrees; thrust_to_pwm's maximum / clip, which pass NaN on;
    round half to even), so the result is the same bit for bit."""
    for r in range(a.shape[0]):
        out[r, 0] = a[r, 0] * _RAD2DEG
        out[r, 1] = a[r, 1] * _RAD2DEG
        out[r, 2] = -(a[r, 2] * _RAD2DEG)
        t = a[r, 3]
        f = (t if (t >= 0.0 or t != t) else 0.0) / 4.0
        g = f - THRUST_C
        g = g if (g >= 0.0 or g != g) else 0.0
        pwm = (-THRUST_B + math.sqrt(THRUST_B * THRUST_B + 4.0 * THRUST_A * g)) / (2.0 * THRUST_A)
        if pwm < 0.0:
            pwm = 0.0
        elif pwm > PWM_MAX:
            pwm = float(PWM_MAX)
        pwm = np.rint(pwm)
        out[r, 3] = 0.0 if pwm < PWM_MIN_EFFECTIVE else pwm


def cflib_to_attitude(roll_deg: float, pitch_deg: float, yawrate_deg: float, thrust: int) -> tuple[float, float, float, float]:
    """Inverse of `attitude_to_cflib`: what the (simulated) firmware makes of a setpoint packet."""
    return (math.radians(roll_deg), math.radians(pitch_deg), -math.radians(yawrate_deg),
            float(pwm_to_thrust(min(int(thrust), UINT16_MAX))))


def yaw_to_cflib(yaw: float) -> float:
    """Yaw angle (rad, CCW) for cflib's position / velocity setpoints, which take degrees CCW."""
    return math.degrees(yaw)


def yaw_rate_to_cflib_world(yaw_rate: float) -> float:
    """Yaw rate (rad/s, CCW) for the generic-commander setpoints (velocity world, hover): deg/s, CCW."""
    return math.degrees(yaw_rate)
