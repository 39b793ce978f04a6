"""Frames and the small-angle attitude mapping (report IV-C, eq. 14), vectorised over drones.

Conventions (drivers/units.py): world x, y, z-up; ZYX Euler angles; a positive pitch tilts
the thrust towards body +x, a positive roll towards body -y; yaw counter-clockwise.
"""
from __future__ import annotations

import numpy as np

from groundstation.control.config import G


def rot2(xy: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotate 2-vectors `xy` (n, 2) counter-clockwise by `angle` (n,) rad: eq. (14)."""
    c, s = np.cos(angle), np.sin(angle)
    x, y = xy[..., 0], xy[..., 1]
    return np.stack((c * x - s * y, s * x + c * y), axis=-1)


def world_to_body(v_world: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """World-frame horizontal vectors (n, 2) into the yawed body frame: eq. (14) with angle -yaw."""
    return rot2(v_world, -np.asarray(yaw))


def body_to_world(v_body: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Body-frame horizontal vectors (n, 2) into the world frame (eq. 14 with angle +yaw)."""
    return rot2(v_body, np.asarray(yaw))


def accel_to_attitude(accel: np.ndarray, yaw: np.ndarray, mass: np.ndarray, max_tilt: float,
                      thrust_max: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Desired world acceleration (n, 3) -> roll, pitch (rad), thrust (N), tilt_sat, thrust_sat.

    Small-angle model of eq. (6): horizontal acceleration g*tan(tilt) in the lean direction,
    so the body-frame acceleration (eq. 14) gives pitch = atan(a_bx / g), roll = -atan(a_by / g).
    The tilt vector is clipped to `max_tilt` keeping its direction; thrust = m (g + a_z) /
    (cos roll cos pitch) clipped to [0, thrust_max]. The two boolean arrays say where a
    limit was hit (for the integrators' anti-windup).
    """
    a_body = world_to_body(accel[:, :2], yaw)
    tilt = np.arctan2(a_body, G)  # (n, 2): [pitch-like, -roll-like]
    mag = np.hypot(tilt[:, 0], tilt[:, 1])
    tilt_sat = mag > max_tilt
    scale = np.where(tilt_sat, max_tilt / np.maximum(mag, 1e-12), 1.0)
    pitch = tilt[:, 0] * scale
    roll = -tilt[:, 1] * scale
    raw = mass * (G + accel[:, 2]) / (np.cos(roll) * np.cos(pitch))
    thrust = np.clip(raw, 0.0, thrust_max)
    thrust_sat = raw != thrust
    return roll, pitch, thrust, tilt_sat, thrust_sat


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles into [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi
