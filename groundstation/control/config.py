"""`[control]` table: the individual system's controller, estimator, profile and avoidance.

All SI (m, s, rad, N). Loaded with `load_control_config(data, where)` (the station config's
`[control]` table, validated by `groundstation.core.schema.load`). Per-drone overrides are a
`DroneGains` (every field optional; `None` inherits the `[control]` value), built from the
station config's `drone.gains` table with `load_drone_gains`.

Tilt-to-speed mapping (report IV-C, Fig. 9). The report treats a tilt as a velocity setpoint
and gives its profile in radians of tilt. In the small-angle model a tilt theta gives a
horizontal acceleration a = g*theta; with the linear drag of eq. (6), m*a = m*g*theta - C*v,
the speed it settles to is v = g * tau * theta with tau = m / C (the drag time constant).

- The report's `position` mode (tilt = velocity command) needs the physical tau: Förster's
  drag at hover, C = 9.1785e-7 kg/rad * 4 * 1939 rad/s = 7.1e-3 kg/s, with m = 0.029 kg gives
  tau = 4.1 s (`tilt_speed_tau`, default 4.0 s).
- The Fig. 9 profile is converted with PROFILE_TAU = 1 s instead: at the physical 4 s its
  tilts would mean 0.6..2.6 m/s, too fast for an indoor arena and for the figure eight's
  0.125 m corners; at 1 s, v_max = 0.065 rad, v_min = 0.015 rad, c = 0.15 rad*m become
  0.638 m/s, 0.147 m/s and 1.47 m^2/s (c multiplies 1/r, so its SI unit is m^2/s). The
  ratios of the report's profile are kept; set SI values in `[control.profile]` to change it.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Literal

from groundstation.core import schema

G = 9.81  # m/s^2
TILT_SPEED_TAU = 4.0  # s, m / C of a Crazyflie 2.1 at hover (see module docstring)
# N, collective thrust of four motors at the firmware's PWM cap (60000): drivers.units'
# pwm_to_thrust(PWM_MAX), the Crazyflie 2.1 thrust curve (tests/control/test_config.py ties the two)
THRUST_MAX = 0.556788224
PROFILE_TAU = 1.0  # s, scale of the Fig. 9 tilt profile in m/s (see module docstring)
FIG9_TILT = (0.065, 0.015, 0.15)  # report Fig. 9: v_max (rad), v_min (rad), c (rad*m)

Mode = Literal["position", "velocity", "onboard"]
Method = Literal["cross_track", "radius", "error_radius", "line_of_sight", "curvature_lengthened"]
METHODS: tuple[Method, ...] = ("cross_track", "radius", "error_radius", "line_of_sight", "curvature_lengthened")


def tilt_to_speed(tilt: float, tau: float = PROFILE_TAU) -> float:
    """Small-angle model: steady speed (m/s) reached with `tilt` rad against drag tau = m/C."""
    return G * tau * tilt


def fig9_profile(tau: float = PROFILE_TAU) -> tuple[float, float, float]:
    """(v_max m/s, v_min m/s, c m^2/s) of the report's Fig. 9 profile under the tilt mapping."""
    return tuple(tilt_to_speed(x, tau) for x in FIG9_TILT)  # type: ignore[return-value]


_FIG9 = fig9_profile()


@dataclass(frozen=True)
class ProfileConfig:
    """Curvature velocity profile (eq. 16): v = v_min + max(v_max - v_min - c/r, 0)."""

    v_max: float = _FIG9[0]  # m/s on a straight line
    v_min: float = _FIG9[1]  # m/s in the sharpest turns
    c: float = _FIG9[2]  # m^2/s, weight of the curvature 1/r
    decel: float = 0.5  # m/s^2: segment speeds are limited so this deceleration reaches the next (0 = off)

    def validate(self) -> None:
        if not 0 < self.v_min <= self.v_max <= 3.0:
            raise ValueError(f"v_min: need 0 < v_min <= v_max <= 3 m/s, got v_min={self.v_min:g}, v_max={self.v_max:g}")
        if not 0 <= self.c <= 100:
            raise ValueError(f"c: must be within 0..100 m^2/s, got {self.c:g}")
        if not 0 <= self.decel <= 20:
            raise ValueError(f"decel: must be within 0..20 m/s^2, got {self.decel:g}")


@dataclass(frozen=True)
class EstimatorConfig:
    """Kalman filter on mocap positions (constant-velocity model) and outlier gate."""

    meas_std: float = 0.001  # m, mocap position noise
    accel_std: float = 4.0  # m/s^2, white-noise acceleration of the constant-velocity model
    max_accel: float = 20.0  # m/s^2, physical bound used by the outlier gate
    gate_margin: float = 0.08  # m, a pose further than margin + max_accel*age^2/2 from prediction is rejected
    reacquire_after: int = 20  # consecutive rejections after which the filter restarts on the pose
    max_pose_age: float = 0.5  # s, estimate is invalid once the last accepted pose is older

    def validate(self) -> None:
        for name, hi in (("meas_std", 1.0), ("accel_std", 100.0), ("max_accel", 100.0), ("gate_margin", 5.0),
                         ("max_pose_age", 10.0)):
            if not 0 < getattr(self, name) <= hi:
                raise ValueError(f"{name}: must be within (0, {hi:g}], got {getattr(self, name):g}")
        if not 1 <= self.reacquire_after <= 10_000:
            raise ValueError(f"reacquire_after: must be within 1..10000, got {self.reacquire_after}")


# Stability bounds of the loop gains (inclusive; units as in DroneGains). Velocity mode is a
# cascade: the position loop (pos_*) must stay well below the inner velocity loop's bandwidth
# (vel_kp, default 6 1/s); the simulator rings by 0.1 m at pos_kp_xy = 5 1/s and oscillates by
# 0.35 m at 10 1/s, so 4 is the bound. The velocity loop acts through the Crazyflie's attitude
# loop and the radio, about T = 0.07 s of lag: an integrator with a lag T is stable for
# k < pi / (2 T) = 22 1/s, so vel_kp <= 20 and the integral terms <= half their P bound. The
# position-mode xy loop (tilt_*, report IV-C1) has no velocity feedback: the simulator's
# tracking error grows from 0.07 m at the defaults (16, 2, 8) to 0.2 m at twice them, the bound.
# Every P gain also keeps k / rate <= 0.5 (a discrete loop at `[station] rate`: StationConfig).
GAIN_BOUNDS: dict[str, float] = {
    "pos_kp_xy": 4.0, "pos_ki_xy": 2.0, "pos_kd_xy": 1.0, "pos_kp_z": 4.0, "pos_ki_z": 2.0, "pos_kd_z": 1.0,
    "tilt_kp_xy": 32.0, "tilt_ki_xy": 8.0, "tilt_kd_xy": 16.0,
    "vel_kp_xy": 20.0, "vel_ki_xy": 10.0, "vel_kp_z": 20.0, "vel_ki_z": 10.0, "yaw_kp": 10.0,
}
P_GAINS = ("pos_kp_xy", "pos_kp_z", "vel_kp_xy", "vel_kp_z", "yaw_kp")  # checked against the loop rate
MASS_RANGE = (0.01, 0.2)  # kg


def gain_problem(name: str, value: float) -> str | None:
    """Why `value` is outside the stability bound of gain `name` (None: inside)."""
    hi = GAIN_BOUNDS.get(name)
    if hi is not None and not 0 <= value <= hi:
        return f"{name}: must be within 0..{hi:g} (its stability bound, groundstation/control/config.py), got {value:g}"
    return None


# upper bounds of the other `[control]` numbers (lower bounds: see ControlConfig.validate), SI units
CONTROL_LIMITS: dict[str, float] = {
    "pos_i_limit_xy": 2.0, "pos_i_limit_z": 2.0, "vel_i_limit_xy": 5.0, "vel_i_limit_z": 5.0, "tilt_i_limit_xy": 2.0,
    "max_speed": 3.0, "max_speed_z": 2.0, "max_yaw_rate": 6.0, "thrust_max": 1.0, "marker_mass": 0.05,
    "tilt_speed_tau": 20.0, "c_error": 1.0, "arrive_radius": 1.0, "follow_radius": 2.0, "los_reach": 5.0,
    "lengthen_k": 100.0, "lengthen_r_sharp": 2.0, "avoidance_radius": 3.0, "avoidance_bias": 5.0,
    "avoidance_passes": 10, "avoidance_predict": 2.0, "avoidance_repulsion": 20.0, "avoidance_uncertainty_rate": 5.0,
    "avoidance_uncertainty_max": 2.0, "avoidance_floor_height": 1.0,
}


@dataclass(frozen=True)
class DroneGains:
    """Per-drone override of the loop gains and mass; `None` keeps the `[control]` value."""

    pos_kp_xy: float | None = None  # 1/s: position error -> velocity command
    pos_ki_xy: float | None = None  # 1/s^2
    pos_kd_xy: float | None = None  # -
    pos_kp_z: float | None = None
    pos_ki_z: float | None = None
    pos_kd_z: float | None = None
    tilt_kp_xy: float | None = None  # position mode: the xy PID (output: velocity = tilt * g * tau)
    tilt_ki_xy: float | None = None
    tilt_kd_xy: float | None = None
    vel_kp_xy: float | None = None  # 1/s: velocity error -> acceleration
    vel_ki_xy: float | None = None  # 1/s^2
    vel_kp_z: float | None = None
    vel_ki_z: float | None = None
    yaw_kp: float | None = None  # 1/s
    mass: float | None = None  # kg including markers

    def validate(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            problem = None if v is None else gain_problem(f.name, float(v))
            if problem:
                raise ValueError(problem)
        if self.mass is not None and not MASS_RANGE[0] <= self.mass <= MASS_RANGE[1]:
            raise ValueError(f"mass: must be within {MASS_RANGE[0]:g}..{MASS_RANGE[1]:g} kg, got {float(self.mass):g}")


GAIN_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(DroneGains))


@dataclass(frozen=True)
class ControlConfig:
    """The `[control]` table. Defaults fly a Crazyflie 2.1 with mocap markers in velocity mode."""

    mode: Mode = "velocity"  # position: report IV-C1 (velocity command = tilt); velocity: VIII; onboard
    # loop gains (defaults for every drone; see DroneGains for per-drone overrides)
    # (velocity mode: the inner PI rejects constant forces, so the outer loop needs no I term)
    pos_kp_xy: float = 2.0
    pos_ki_xy: float = 0.0
    pos_kd_xy: float = 0.0
    pos_kp_z: float = 2.0
    pos_ki_z: float = 0.0
    pos_kd_z: float = 0.0
    # position mode (report IV-C1, tilt = velocity command / (g tau)): the xy loop's output is
    # divided by tau = 4 s and there is no velocity feedback, so it has its own xy gains, about
    # tau times larger and with a D term for damping (section VIII: without velocity feedback
    # it overshoots). Tuned on the simulator's Lissajous run (BENCHMARKS.md).
    tilt_kp_xy: float = 16.0
    tilt_ki_xy: float = 2.0
    tilt_kd_xy: float = 8.0
    vel_kp_xy: float = 6.0
    vel_ki_xy: float = 1.0
    vel_kp_z: float = 6.0
    vel_ki_z: float = 3.0
    yaw_kp: float = 2.0
    # anti-windup: bound on each integral term's contribution to its loop output
    pos_i_limit_xy: float = 0.2  # m/s
    pos_i_limit_z: float = 0.3  # m/s
    vel_i_limit_xy: float = 1.0  # m/s^2
    vel_i_limit_z: float = 2.0  # m/s^2
    tilt_i_limit_xy: float = 0.8  # m/s (position mode)
    # limits
    max_tilt: float = 0.35  # rad (firmware: 20 deg)
    max_speed: float = 1.0  # m/s horizontal velocity command
    max_speed_z: float = 0.5  # m/s
    max_yaw_rate: float = 1.5  # rad/s
    thrust_max: float = THRUST_MAX  # N, collective at the firmware's PWM cap
    # vehicle
    mass: float = 0.029  # kg, Crazyflie 2.1 (firmware default)
    marker_mass: float = 0.003  # kg, mocap markers and mount
    tilt_speed_tau: float = TILT_SPEED_TAU  # s, tilt -> speed in `position` mode (module docstring)
    # path following (IV-C2, Appendix C)
    path_method: Method = "cross_track"
    c_error: float = 0.05  # m, switch segment this far before the normal plane at its end
    arrive_radius: float = 0.10  # m, path_done once the final waypoint is this close
    follow_radius: float = 0.15  # m, radius and error-radius methods (Appendix C-A, C-B)
    los_reach: float = 0.5  # m, line of sight (C-C): farthest waypoint considered
    lengthen_k: float = 1.0  # Appendix C-D gain k of c = k (1 - kappa_n) (report: 15 for its 1 kg point mass)
    lengthen_r_sharp: float = 0.1  # m, turns this tight (or tighter) count as kappa_n = 1
    profile: ProfileConfig = field(default_factory=ProfileConfig)
    # collision avoidance (IV-D, Algorithm 1)
    avoidance: bool = True
    avoidance_radius: float = 0.5  # m, r of Algorithm 1 (report: 50 cm)
    avoidance_bias: float = 1.0  # tangential bias: removed approach speed re-added to the right (0 = report)
    avoidance_passes: int = 3  # sweeps over the neighbours (1 = Algorithm 1 exactly)
    avoidance_predict: float = 0.3  # s, pairs judged at their closest approach within this horizon (0 = report)
    avoidance_repulsion: float = 2.0  # 1/s, closer than safe distance: move apart at repulsion*(safe - d) (0 = report)
    avoidance_safe_distance: float = 0.42  # m, < avoidance_radius; holds closer than this are pushed apart
    # a drone's estimate coasts (dead reckoning) once mocap stops: its pairs' radius and safe
    # distance grow by this rate times the age of its last pose, up to the max (0 = report)
    avoidance_uncertainty_rate: float = 1.0  # m/s (soak: blind drones drifted 0.27 m in 0.84 s, 0.19 m in 0.2 s)
    avoidance_uncertainty_max: float = 0.6  # m (0.3 was too little: a blind drone drifted 0.58 m in 1.8 s onto one on its path)
    # drones not flown by the station but seen by mocap in the air (lost by radio, drifting) are
    # obstacles too; below this height they lie on the floor and are none (drones land beside
    # them: where to land clear of them is the failsafes' choice, safety/landing.py)
    avoidance_floor_height: float = 0.15  # m
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)

    def validate(self) -> None:
        for name in GAIN_FIELDS:
            problem = gain_problem(name, getattr(self, name)) if name != "mass" else None
            if problem:
                raise ValueError(problem)
        positive = ("max_tilt", "max_speed", "max_speed_z", "max_yaw_rate", "thrust_max", "mass",
                    "tilt_speed_tau", "c_error", "arrive_radius", "follow_radius", "los_reach", "lengthen_r_sharp",
                    "avoidance_radius", "pos_i_limit_xy", "pos_i_limit_z", "vel_i_limit_xy", "vel_i_limit_z",
                    "tilt_i_limit_xy")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}: must be positive, got {getattr(self, name)}")
        if self.max_tilt >= 0.8:
            raise ValueError(f"max_tilt: the small-angle model needs < 0.8 rad, got {self.max_tilt}")
        for name in ("marker_mass", "lengthen_k", "avoidance_bias", "avoidance_predict", "avoidance_repulsion",
                     "avoidance_uncertainty_rate", "avoidance_uncertainty_max"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must be >= 0")
        if self.avoidance_floor_height < 0:
            raise ValueError("avoidance_floor_height: must be >= 0")
        if not 0 <= self.avoidance_safe_distance < self.avoidance_radius:
            raise ValueError("avoidance_safe_distance: must be within 0..avoidance_radius")
        if self.avoidance_passes < 1:
            raise ValueError("avoidance_passes: must be >= 1")
        for name, hi in CONTROL_LIMITS.items():
            v = getattr(self, name)
            if not v <= hi:
                raise ValueError(f"{name}: must be at most {hi:g}, got {float(v):g}")
        if not MASS_RANGE[0] <= self.mass <= MASS_RANGE[1]:
            raise ValueError(f"mass: must be within {MASS_RANGE[0]:g}..{MASS_RANGE[1]:g} kg, got {self.mass:g}")
        if self.thrust_max <= self.total_mass * G:
            raise ValueError(f"thrust_max: {self.thrust_max} N cannot lift {self.total_mass} kg")

    @property
    def total_mass(self) -> float:
        return self.mass + self.marker_mass

    def base_gains(self) -> DroneGains:
        """The `[control]` gains as a fully specified DroneGains (mass includes markers)."""
        vals = {name: float(getattr(self, name)) for name in GAIN_FIELDS if name != "mass"}
        return DroneGains(mass=self.total_mass, **vals)

    def resolve(self, override: DroneGains | None) -> DroneGains:
        """`override` with every `None` filled from this config."""
        base = self.base_gains()
        if override is None:
            return base
        return replace(base, **{k: getattr(override, k) for k in GAIN_FIELDS if getattr(override, k) is not None})


def load_control_config(data: dict, where: str) -> ControlConfig:
    """Validate the station config's `[control]` table (ConfigError names file and field)."""
    return schema.load(ControlConfig, data, where, "control")


def load_drone_gains(data: dict, where: str, path: str = "drone.gains") -> DroneGains:
    """Validate a drone's `gains` table into a DroneGains (ConfigError names file and field)."""
    return schema.load(DroneGains, data, where, path)
