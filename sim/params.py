"""Physical parameters of a Crazyflie 2.1 (report section IV-A, eq. 6-9), each with its source.

All values SI. `QuadParams()` is a stock Crazyflie 2.1; override any field, e.g.
`QuadParams(extra_mass=0.004)` for mocap markers (the report's experiment flew with markers).
`as_array()` packs the values in the fixed order the compiled kernel reads (`P_*` indices).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Indices into the packed parameter vector read by the numba kernel (sim/kernel.py).
P_MASS, P_G, P_IXX, P_IYY, P_IZZ, P_ARM, P_KAPPA, P_IR, P_TAU = range(9)
P_KDXY, P_KDZ, P_TA, P_TB, P_TC, P_WS, P_WO, P_DRAG_ON = range(9, 17)
P_CRASH_V, P_COLL_D, P_CAP_AS, P_RINT, P_I_IDLE, P_I_PER_G = range(17, 23)
P_ACC_BIAS = 23
# derived reciprocals (the kernel multiplies instead of dividing)
P_INV_M, P_INV_IXX, P_INV_IYY, P_INV_IZZ, P_INV_TAU, P_INV_WS, P_INV_WO = range(24, 31)
N_PARAMS = 31


@dataclass(frozen=True)
class QuadParams:
    """Crazyflie 2.1 model constants (SI). `mass` is the total = base + extra_mass."""

    # Mass: 0.027 kg for the 2.0 (Förster 2015, ch. 2); 0.029 kg is the firmware's
    # CF 2.1 default (crazyflie-firmware platform_defaults_cf2.h, CF_MASS).
    base_mass: float = 0.029
    # Markers, decks, etc. added on top (user override, e.g. the report's mocap markers).
    extra_mass: float = 0.0
    g: float = 9.81
    # Inertia diag (kg m^2): Förster 2015, ch. 2 (swinging experiments), CF 2.0 frame.
    ixx: float = 16.571710e-6
    iyy: float = 16.655602e-6
    izz: float = 29.261652e-6
    # Motor to centre distance per body axis (X layout): 0.046 m diagonal / sqrt(2)
    # (crazyflie-firmware, ARM_LENGTH 0.046 m, power_distribution_quadrotor.c).
    arm: float = 0.046 / math.sqrt(2.0)
    # Rotor drag-torque to thrust ratio (m): Förster 2015, ch. 3 (0.005964552);
    # firmware uses the same constant.
    kappa: float = 0.005964552
    # Rotor + propeller spin inertia (kg m^2), gyroscopic term of eq. 9. No published
    # identification: estimated from a 0.24 g, 45 mm propeller (thin rod, m L^2/12 ~ 4e-8)
    # plus the coreless rotor (~1e-8). Its effect on a Crazyflie is tiny.
    rotor_inertia: float = 5.0e-8
    # First-order motor time constant (s). Assumed, typical of the 7x16 mm coreless
    # motors and the value common in Crazyflie simulators; Förster 2015 ch. 3 identifies
    # the motor transfer function but we could not verify its number here.
    motor_tau: float = 0.015
    # Aerodynamic drag, Förster 2015 ch. 4: F = -K * (sum of rotor speeds) * v, with
    # K = diag(9.1785e-7, 9.1785e-7, 10.311e-7) kg/rad. This is eq. 6's C = K * sum(w_i).
    kdrag_xy: float = 9.1785e-7
    kdrag_z: float = 10.311e-7
    drag: bool = True
    # Thrust per motor vs PWM, F = a p^2 + b p + c (N), Förster 2015 ch. 3 (same as drivers.units).
    thrust_a: float = 2.130295e-11
    thrust_b: float = 1.032633e-6
    thrust_c: float = 5.48456e-4
    # Rotor speed vs PWM, w = s p + o (rad/s), Förster 2015 ch. 3.
    omega_slope: float = 0.04076521
    omega_offset: float = 380.8359
    # Ground contact: landing faster than this (m/s, downwards) is a crash. Chosen: a
    # Crazyflie survives drops of ~5 cm (1 m/s) on its motor mounts, more breaks props.
    crash_speed: float = 1.0
    # Two drones whose centres come closer than this (m) have collided: the props
    # (92 mm tip to tip) touch well before that, 0.1 m is the brief's threshold.
    collision_distance: float = 0.1
    # Battery: 250 mAh 1S LiPo (Crazyflie 2.1 kit).
    battery_capacity_mah: float = 250.0
    # Internal resistance (ohm): Bitcraze PWM-to-thrust investigation (voltage 4.01 V at
    # 0.24 A, 3.67 V at 2.11 A), (4.01 - 3.67) / (2.11 - 0.24) ~ 0.18 ohm.
    battery_r_internal: float = 0.18
    # Current draw I = i_idle + i_per_gram * total thrust in grams: straight-line fit of
    # the same Bitcraze table (0.24 A at 0 g, 0.94 A at 10.9 g, 2.11 A at 28.6 g).
    current_idle: float = 0.24
    current_per_gram: float = 0.0655
    # Accelerometer bias std (m/s^2) per axis, drawn once per drone from the seed:
    # makes the onboard estimate drift when extpose stops (firmware dead-reckoning).
    accel_bias_std: float = 0.02

    @property
    def mass(self) -> float:
        return self.base_mass + self.extra_mass

    def hover_pwm(self) -> float:
        """Per-motor PWM whose Förster thrust balances the weight (about 38,200 at 29 g)."""
        f = self.mass * self.g / 4.0
        a, b, c = self.thrust_a, self.thrust_b, self.thrust_c
        return (-b + math.sqrt(b * b + 4 * a * (f - c))) / (2 * a)

    def as_array(self) -> np.ndarray:
        p = np.zeros(N_PARAMS)
        p[P_MASS], p[P_G] = self.mass, self.g
        p[P_IXX], p[P_IYY], p[P_IZZ] = self.ixx, self.iyy, self.izz
        p[P_ARM], p[P_KAPPA], p[P_IR], p[P_TAU] = self.arm, self.kappa, self.rotor_inertia, self.motor_tau
        p[P_KDXY], p[P_KDZ] = self.kdrag_xy, self.kdrag_z
        p[P_TA], p[P_TB], p[P_TC] = self.thrust_a, self.thrust_b, self.thrust_c
        p[P_WS], p[P_WO] = self.omega_slope, self.omega_offset
        p[P_DRAG_ON] = 1.0 if self.drag else 0.0
        p[P_CRASH_V], p[P_COLL_D] = self.crash_speed, self.collision_distance
        p[P_CAP_AS] = self.battery_capacity_mah * 3.6
        p[P_RINT], p[P_I_IDLE], p[P_I_PER_G] = self.battery_r_internal, self.current_idle, self.current_per_gram
        p[P_ACC_BIAS] = self.accel_bias_std
        p[P_INV_M], p[P_INV_IXX], p[P_INV_IYY], p[P_INV_IZZ] = 1 / self.mass, 1 / self.ixx, 1 / self.iyy, 1 / self.izz
        p[P_INV_TAU], p[P_INV_WS], p[P_INV_WO] = 1 / self.motor_tau, 1 / self.omega_slope, 1 / self.omega_offset
        return p

    def validate(self) -> None:
        for name in ("base_mass", "ixx", "iyy", "izz", "arm", "kappa", "motor_tau", "g",
                     "battery_capacity_mah", "crash_speed", "collision_distance"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}: must be > 0")
        if self.extra_mass < 0:
            raise ValueError("extra_mass: must be >= 0")
        if self.mass * self.g / 4.0 >= self.thrust_a * 60000**2 + self.thrust_b * 60000 + self.thrust_c:
            raise ValueError("extra_mass: too heavy, the motors cannot lift it")
