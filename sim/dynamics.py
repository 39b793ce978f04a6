"""Rigid-body quadrotor dynamics, report section IV-A, eq. 6-9, in quaternion form.

State of one drone, 17 numbers (`X_*` offsets): position xi (3, world, m), velocity (3),
attitude quaternion q = (x, y, z, w) body->world (4), body rates Omega (3, rad/s), rotor
speeds w_1..w_4 (4, rad/s). Equations:

    m xi''    = -m g e_z + R e_z T - C (xi' - v_wind)                (eq. 6)
    I Omega'  = -Omega x I Omega - G + tau                           (eq. 7)
    T = sum F(w_i),  tau = X-layout moments of the F(w_i)            (eq. 8)
    G = Omega x (0, 0, I_r sum s_i w_i)                              (eq. 9)
    q'        = q (x) (Omega, 0) / 2     (replaces the ZYX Euler rates of eq. 10-13)
    w_i'      = (w_target_i - w_i) / tau_m                           (first-order motors)

Integration (`rk4_step`): fixed-step classic RK4 of the 13 rigid-body states, with the
motor equation (linear, constant target over a step) solved exactly at the stage times.

The quaternion form is equivalent to eq. 10-13 (R of eq. 10 is `quat_to_rotation`) without
the gimbal singularity of W^-1 at pitch = +-90 deg. eq. 8 is written for a "+" frame; the
Crazyflie flies "x": motor i sits at (+-d, +-d) with d = arm per axis, M1 front right
(CW), M2 back right (CCW), M3 back left (CW), M4 front left (CCW), s_i = -1 for CW rotors.
F(w) composes Förster's two fits (w = s p + o, F = a p^2 + b p + c), i.e. eq. 8's
b w^2 with b = F(w) / w^2 (~1.9e-8 N s^2 at hover); below w = o it falls as w^2.
C = K * sum(w_i) (Förster's rotor-speed-proportional drag), diagonal in the world frame.

`rk4_step` advances one drone in place (numba); `derivatives_np` / `rk4_step_np` are the
same model in plain vectorised numpy for all drones at once (test oracle, benchmark baseline).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from sim.params import (
    P_ARM,
    P_DRAG_ON,
    P_G,
    P_INV_IXX,
    P_INV_IYY,
    P_INV_IZZ,
    P_INV_M,
    P_INV_TAU,
    P_INV_WO,
    P_INV_WS,
    P_IR,
    P_IXX,
    P_IYY,
    P_IZZ,
    P_KAPPA,
    P_KDXY,
    P_KDZ,
    P_MASS,
    P_TA,
    P_TAU,
    P_TB,
    P_TC,
    P_WO,
    P_WS,
)

X_POS, X_VEL, X_Q, X_W, X_ROT, NX = 0, 3, 6, 10, 13, 17


@njit(cache=True, error_model="numpy", inline="always")
def rotor_force(w, prm):
    """Thrust (N) of one rotor spinning at w rad/s (Förster 2015 fits composed)."""
    w0 = prm[P_WO]
    if w <= w0:
        r = max(w, 0.0) * prm[P_INV_WO]
        return prm[P_TC] * r * r
    p = (w - w0) * prm[P_INV_WS]
    return (prm[P_TA] * p + prm[P_TB]) * p + prm[P_TC]


@njit(cache=True, error_model="numpy", inline="always")
def rotor_target(pwm, prm):
    """Steady-state rotor speed (rad/s) for a motor PWM command (0 = motor off)."""
    if pwm <= 0.0:
        return 0.0
    return prm[P_WS] * pwm + prm[P_WO]


@njit(cache=True, error_model="numpy")
def rk4_step(x, i, dt, wt, health, wind, prm, work):
    """One step of drone i (row of x) in place: classic RK4 for the rigid body (13 states),
    the linear first-order motors solved exactly, w(t) = w_t + (w0 - w_t) exp(-t / tau), and
    evaluated at the RK4 stage times t, t + h/2 (k2 and k3 share it) and t + h.
    work: (8, 17) scratch; rows 0-3 the k's, 4 the stage state, 5-7 rotor terms per time.
    The derivative (eq. 6-9) is written once, in the stage loop, to keep compile time low."""
    e1 = np.exp(-0.5 * dt * prm[P_INV_TAU])
    for r in range(3):  # rotor speeds, forces, speed sum (drag), momentum (gyro) at t, t+h/2, t+h
        e = 1.0 if r == 0 else (e1 if r == 1 else e1 * e1)
        wsum = 0.0
        for j in range(4):
            w = wt[j] + (x[i, 13 + j] - wt[j]) * e
            work[5 + r, j] = w
            work[5 + r, 4 + j] = health[i, j] * rotor_force(w, prm)
            wsum += max(w, 0.0)
        work[5 + r, 8] = wsum
        work[5 + r, 9] = prm[P_IR] * (-work[5 + r, 0] + work[5 + r, 1] - work[5 + r, 2] + work[5 + r, 3])
    for j in range(13):
        work[4, j] = x[i, j]
    im = prm[P_INV_M]
    d = prm[P_ARM]
    ixx, iyy, izz = prm[P_IXX], prm[P_IYY], prm[P_IZZ]
    for stage in range(4):
        r = 5 if stage == 0 else (6 if stage < 3 else 7)
        f1, f2, f3, f4 = work[r, 4], work[r, 5], work[r, 6], work[r, 7]
        wsum, hr = work[r, 8], work[r, 9]
        vx, vy, vz = work[4, 3], work[4, 4], work[4, 5]
        qx, qy, qz, qw = work[4, 6], work[4, 7], work[4, 8], work[4, 9]
        ox, oy, oz = work[4, 10], work[4, 11], work[4, 12]
        thrust = f1 + f2 + f3 + f4
        bx = 2.0 * (qx * qz + qy * qw)  # R e_z, third column of eq. 10's R
        by = 2.0 * (qy * qz - qx * qw)
        bz = 1.0 - 2.0 * (qx * qx + qy * qy)
        cxy = prm[P_KDXY] * wsum * prm[P_DRAG_ON]
        cz = prm[P_KDZ] * wsum * prm[P_DRAG_ON]
        k = work[stage]
        k[0] = vx
        k[1] = vy
        k[2] = vz
        k[3] = (bx * thrust - cxy * (vx - wind[i, 0])) * im  # eq. 6
        k[4] = (by * thrust - cxy * (vy - wind[i, 1])) * im
        k[5] = (bz * thrust - cz * (vz - wind[i, 2])) * im - prm[P_G]
        tx = d * (-f1 - f2 + f3 + f4)  # eq. 8, X layout
        ty = d * (-f1 + f2 + f3 - f4)
        tz = prm[P_KAPPA] * (f1 - f2 + f3 - f4)
        # eq. 7: I Omega' = -Omega x I Omega - Omega x (0, 0, hr) + tau   (G of eq. 9)
        k[10] = (-(oy * izz * oz - oz * iyy * oy) - oy * hr + tx) * prm[P_INV_IXX]
        k[11] = (-(oz * ixx * ox - ox * izz * oz) + ox * hr + ty) * prm[P_INV_IYY]
        k[12] = (-(ox * iyy * oy - oy * ixx * ox) + tz) * prm[P_INV_IZZ]
        k[6] = 0.5 * (qw * ox + qy * oz - qz * oy)
        k[7] = 0.5 * (qw * oy + qz * ox - qx * oz)
        k[8] = 0.5 * (qw * oz + qx * oy - qy * ox)
        k[9] = -0.5 * (qx * ox + qy * oy + qz * oz)
        if stage < 3:
            c = 0.5 * dt if stage < 2 else dt
            for j in range(13):
                work[4, j] = x[i, j] + c * k[j]
    h6 = dt / 6.0
    for j in range(13):
        x[i, j] += h6 * (work[0, j] + 2.0 * work[1, j] + 2.0 * work[2, j] + work[3, j])
    for j in range(4):
        x[i, 13 + j] = work[7, j]
    inq = 1.0 / np.sqrt(x[i, 6] ** 2 + x[i, 7] ** 2 + x[i, 8] ** 2 + x[i, 9] ** 2)
    for j in range(6, 10):
        x[i, j] *= inq


@njit(cache=True, error_model="numpy")
def open_loop(s0, wt, health, wind, prm, dt, nsteps):
    """Integrate one drone with fixed rotor targets (no firmware, no floor); returns (nsteps+1, 17)."""
    out = np.empty((nsteps + 1, NX))
    s = np.empty((1, NX))
    h = np.empty((1, 4))
    v = np.empty((1, 3))
    for j in range(NX):
        s[0, j] = s0[j]
    for j in range(4):
        h[0, j] = health[j]
    for j in range(3):
        v[0, j] = wind[j]
    work = np.empty((8, NX))
    out[0] = s[0]
    for k in range(nsteps):
        rk4_step(s, 0, dt, wt, h, v, prm, work)
        for j in range(NX):
            out[k + 1, j] = s[0, j]
    return out


def quat_to_rotation(q: np.ndarray) -> np.ndarray:
    """R (n, 3, 3) of eq. 10 from quaternions (n, 4) in (x, y, z, w) order."""
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (roll, pitch, yaw) in rad, (n, 3), from (x, y, z, w) quaternions."""
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], -1)


def rotor_force_np(w: np.ndarray, prm: np.ndarray) -> np.ndarray:
    w0 = prm[P_WO]
    p = (w - w0) / prm[P_WS]
    high = (prm[P_TA] * p + prm[P_TB]) * p + prm[P_TC]
    low = prm[P_TC] * (np.maximum(w, 0.0) / w0) ** 2
    return np.where(w <= w0, low, high)


def derivatives_np(x: np.ndarray, wt: np.ndarray, health: np.ndarray, wind: np.ndarray, prm: np.ndarray) -> np.ndarray:
    """Vectorised numpy twin of `deriv` for all drones: x (n, 17), wt/health (n, 4), wind (n, 3)."""
    f = health * rotor_force_np(x[:, 13:17], prm)
    thrust = f.sum(1)
    R = quat_to_rotation(x[:, 6:10])
    wsum = np.maximum(x[:, 13:17], 0.0).sum(1) if prm[P_DRAG_ON] else np.zeros(len(x))
    c = np.stack([prm[P_KDXY] * wsum, prm[P_KDXY] * wsum, prm[P_KDZ] * wsum], -1)
    acc = (R[:, :, 2] * thrust[:, None] - c * (x[:, 3:6] - wind)) / prm[P_MASS]
    acc[:, 2] -= prm[P_G]
    d = prm[P_ARM]
    tau = np.stack([d * (-f[:, 0] - f[:, 1] + f[:, 2] + f[:, 3]),
                    d * (-f[:, 0] + f[:, 1] + f[:, 2] - f[:, 3]),
                    prm[P_KAPPA] * (f[:, 0] - f[:, 1] + f[:, 2] - f[:, 3])], -1)
    inertia = np.array([prm[P_IXX], prm[P_IYY], prm[P_IZZ]])
    om = x[:, 10:13]
    hr = prm[P_IR] * (x[:, 13:17] * np.array([-1.0, 1.0, -1.0, 1.0])).sum(1)
    gyro = np.cross(om, np.stack([np.zeros_like(hr), np.zeros_like(hr), hr], -1))
    domega = (-np.cross(om, inertia * om) - gyro + tau) / inertia
    qv, qw = x[:, 6:9], x[:, 9:10]
    dq = np.concatenate([0.5 * (qw * om + np.cross(qv, om)), -0.5 * (qv * om).sum(1, keepdims=True)], 1)
    dw = (wt - x[:, 13:17]) / prm[P_TAU]
    return np.concatenate([x[:, 3:6], acc, dq, domega, dw], 1)


def rk4_step_np(x: np.ndarray, dt: float, wt, health, wind, prm) -> np.ndarray:
    """One step of all drones in numpy, the same scheme as `rk4_step` (RK4 on the rigid body,
    exact first-order motors); the baseline the benchmark compares against."""
    w0 = x[:, 13:17]
    e1 = np.exp(-0.5 * dt * prm[P_INV_TAU])
    wm = wt + (w0 - wt) * e1
    we = wt + (w0 - wt) * (e1 * e1)

    def body(s, w):
        y = np.concatenate([s, w], 1)
        return derivatives_np(y, wt, health, wind, prm)[:, :13]

    s = x[:, :13]
    k1 = body(s, w0)
    k2 = body(s + 0.5 * dt * k1, wm)
    k3 = body(s + 0.5 * dt * k2, wm)
    k4 = body(s + dt * k3, we)
    out = np.concatenate([s + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4), we], 1)
    out[:, 6:10] /= np.linalg.norm(out[:, 6:10], axis=1, keepdims=True)
    return out
