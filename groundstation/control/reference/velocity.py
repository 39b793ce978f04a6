"""Velocity loop (the report's recommendation, section VIII): the estimated velocity closes
an inner loop, so the drone does not overshoot a position it reaches with speed.

velocity mode: a = PI(v_cmd - v_est) per axis, then the small-angle attitude mapping.
position mode (the report's IV-C1 as printed): the horizontal velocity command *is* the
tilt, tilt = v / (g tau), i.e. a = v_cmd / tau with no velocity feedback; only z keeps the
inner loop (the report assumes an altitude control that "responds faster").
"""
from __future__ import annotations

import numpy as np

from groundstation.control.reference.position import pid


def velocity_loop(v_cmd: np.ndarray, v_est: np.ndarray, integ: np.ndarray, gains: dict, dt: float,
                  freeze: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Desired world acceleration (n, 3) = PI(v_cmd - v_est); returns (accel, new integral)."""
    err = v_cmd - v_est
    zero = np.zeros_like(err)
    return pid(err, zero, integ, gains["vel_kp"], gains["vel_ki"], 0.0, gains["vel_ilim"], dt, freeze)


def tilt_as_velocity(v_cmd_xy: np.ndarray, tau: float) -> np.ndarray:
    """Report IV-C1: horizontal acceleration (n, 2) whose tilt equals the velocity command."""
    return v_cmd_xy / tau
