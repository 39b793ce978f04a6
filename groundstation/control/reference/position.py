"""Position loop (report IV-C1): PID on the position error -> world-frame velocity command.

Vectorised over drones and axes; gains are arrays (n, 3) (xy, xy, z per drone). The
integral is stored as its contribution to the output (ki * integral of e), so it is clamped
directly to the i-limit and a run-time gain change causes no bump. Anti-windup: clamping,
plus conditional integration (no integration on axes whose output saturated last tick).
"""
from __future__ import annotations

import numpy as np


def pid(err: np.ndarray, derr: np.ndarray, integ: np.ndarray, kp: np.ndarray, ki: np.ndarray, kd: np.ndarray | float,
        i_limit: np.ndarray, dt: float, freeze: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """out = kp e + I + kd de, I <- clip(I + ki e dt, +-i_limit) except where `freeze`.

    All arrays broadcast to (n, 3) (`kd` may be a scalar: 0 for a PI loop). Returns (out, new I).
    """
    grow = integ + ki * err * dt
    new = np.where(freeze, integ, grow)
    new = np.clip(new, -i_limit, i_limit)
    return kp * err + new + kd * derr, new


def clip_velocity(v: np.ndarray, max_xy: float, max_z: float) -> tuple[np.ndarray, np.ndarray]:
    """Clip the horizontal speed (keeping direction) and |v_z|; returns (v, saturated (n, 3))."""
    sp = np.hypot(v[:, 0], v[:, 1])
    scale = np.minimum(1.0, max_xy / np.maximum(sp, 1e-12))
    out = v.copy()
    out[:, :2] *= scale[:, None]
    out[:, 2] = np.clip(v[:, 2], -max_z, max_z)
    sat = np.empty(v.shape, dtype=bool)
    sat[:, 0] = sat[:, 1] = scale < 1.0
    sat[:, 2] = np.abs(v[:, 2]) > max_z
    return out, sat


def position_loop(err: np.ndarray, derr: np.ndarray, v_ff: np.ndarray, integ: np.ndarray, gains: dict,
                  dt: float, freeze: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """v_cmd = v_ff + PID(e): world velocity command (n, 3) before limits, and the new integral."""
    out, integ = pid(err, derr, integ, gains["pos_kp"], gains["pos_ki"], gains["pos_kd"],
                     gains["pos_ilim"], dt, freeze)
    return v_ff + out, integ
