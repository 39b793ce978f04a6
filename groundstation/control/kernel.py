"""Compiled (numba) fast path of one tick: the Kalman step and the control law for all drones.

The laws live, readable and unit-tested, in estimator.py (filterpy-equivalent KF),
pathfollow.py (eq. 15), position.py / velocity.py (PID, anti-windup), avoidance.py
(Algorithm 1 + bias) and attitude.py (eq. 14, small-angle model). These kernels do exactly
the same arithmetic in one pass per drone, because ~150 small numpy calls per tick cost
~1 ms for 50 drones while the compiled loop costs microseconds. Tests check the kernels
against the numpy laws on random fleets (tests/control/test_kernel.py).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from groundstation.control.avoidance import avoid_kernel

G = 9.81
ST_NONE, ST_ACCEPT, ST_REJECT, ST_REACQUIRE, ST_INIT = 0, 1, 2, 3, 4


@njit(cache=True)
def kf_tick(x, P, z, dt, Q, R, seen, last_accept, reject_count, t, gate_margin, max_accel, reacquire_after,
            status, jump_out, gate_out):  # pragma: no cover - compiled
    """Predict every filter by dt, then gate and fuse the poses z (NaN rows: none). In place."""
    n = x.shape[0]
    for i in range(n):
        status[i] = ST_NONE
        if dt > 0.0:
            for a in range(3):
                x[i, a, 0] += dt * x[i, a, 1]
            p00, p01, p10, p11 = P[i, 0, 0], P[i, 0, 1], P[i, 1, 0], P[i, 1, 1]
            # F P F' + Q, F = [[1, dt], [0, 1]]
            P[i, 0, 0] = p00 + dt * (p10 + p01) + dt * dt * p11 + Q[0, 0]
            P[i, 0, 1] = p01 + dt * p11 + Q[0, 1]
            P[i, 1, 0] = p10 + dt * p11 + Q[1, 0]
            P[i, 1, 1] = p11 + Q[1, 1]
        if not (np.isfinite(z[i, 0]) and np.isfinite(z[i, 1]) and np.isfinite(z[i, 2])):
            continue
        if not seen[i]:
            _kf_reset(x, P, z, i, R, seen, last_accept, reject_count, t)
            status[i] = ST_INIT
            continue
        d0, d1, d2 = z[i, 0] - x[i, 0, 0], z[i, 1] - x[i, 1, 0], z[i, 2] - x[i, 2, 0]
        jump = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        age = t - last_accept[i]
        gate = gate_margin + 0.5 * max_accel * age * age
        jump_out[i] = jump
        gate_out[i] = gate
        if jump > gate:
            reject_count[i] += 1
            if reject_count[i] >= reacquire_after:
                _kf_reset(x, P, z, i, R, seen, last_accept, reject_count, t)
                status[i] = ST_REACQUIRE
            else:
                status[i] = ST_REJECT
            continue
        p00, p01, p10, p11 = P[i, 0, 0], P[i, 0, 1], P[i, 1, 0], P[i, 1, 1]
        s = p00 + R
        k0, k1 = p00 / s, p10 / s
        for a in range(3):
            inn = z[i, a] - x[i, a, 0]
            x[i, a, 0] += k0 * inn
            x[i, a, 1] += k1 * inn
        # Joseph form (I - K H) P (I - K H)' + K R K', I - K H = [[1 - k0, 0], [-k1, 1]]
        a00, a10 = 1.0 - k0, -k1
        m00, m01 = a00 * p00, a00 * p01
        m10, m11 = a10 * p00 + p10, a10 * p01 + p11
        P[i, 0, 0] = m00 * a00 + R * k0 * k0
        P[i, 0, 1] = m00 * a10 + m01 + R * k0 * k1
        P[i, 1, 0] = m10 * a00 + R * k1 * k0
        P[i, 1, 1] = m10 * a10 + m11 + R * k1 * k1
        last_accept[i] = t
        reject_count[i] = 0
        status[i] = ST_ACCEPT


@njit(cache=True)
def _kf_reset(x, P, z, i, R, seen, last_accept, reject_count, t):  # pragma: no cover - compiled
    for a in range(3):
        x[i, a, 0] = z[i, a]
        x[i, a, 1] = 0.0
    P[i, 0, 0], P[i, 0, 1], P[i, 1, 0], P[i, 1, 1] = R, 0.0, 0.0, 1.0
    seen[i] = True
    last_accept[i] = t
    reject_count[i] = 0


class TickInput(NamedTuple):
    """This tick's view of the fleet (n drones): positions (n, 3) m, velocities (n, 3) m/s, yaw (n,)
    rad; who flies under control (`fly`), who flies blind (`blind`: hover thrust), who is an
    avoidance obstacle (`seen`, at `x_seen`, radius grown by `grow` m for coasting estimates)."""

    x: np.ndarray
    v: np.ndarray
    yaw: np.ndarray
    fly: np.ndarray
    blind: np.ndarray
    seen: np.ndarray
    x_seen: np.ndarray
    grow: np.ndarray


class TickPaths(NamedTuple):
    """What each drone follows: `kind` (0 idle, 1 hold at `hold_pos`, 2 path), packed paths
    (waypoints W (n, K, 3), unit tangents T, segment speeds S (n, K-1) m/s, segment counts
    `nseg`, current segment `idx`, advanced in place), `use_path` (eq. 15 here) or the
    Appendix C setpoint computed outside (`ext_err`, `ext_sp`, `ext_ect`)."""

    kind: np.ndarray
    hold_pos: np.ndarray
    W: np.ndarray
    T: np.ndarray
    S: np.ndarray
    nseg: np.ndarray
    idx: np.ndarray
    use_path: np.ndarray
    ext_err: np.ndarray
    ext_sp: np.ndarray
    ext_ect: np.ndarray


class TickGains(NamedTuple):
    """Per-drone gains, (n, 3) per axis: outer position PID, inner velocity PI with their
    integrator limits; (n,) yaw P gain and mass (kg)."""

    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    ilim: np.ndarray
    vkp: np.ndarray
    vki: np.ndarray
    vilim: np.ndarray
    yaw_kp: np.ndarray
    mass: np.ndarray


class TickMemory(NamedTuple):
    """State kept between ticks, updated in place: integrators, saturation flags, yaw references."""

    i_pos: np.ndarray
    i_vel: np.ndarray
    sat_v: np.ndarray
    sat_a: np.ndarray
    yaw_ref: np.ndarray


class TickLimits(NamedTuple):
    """Scalars of the law (SI): tick dt (s), speed limits (m/s), path switching distance
    `c_error` and end deceleration `decel` (m/s^2), tilt mode with its speed constant `tau`
    (s), tilt (rad), thrust (N) and yaw-rate (rad/s) limits."""

    dt: float
    max_speed: float
    max_speed_z: float
    c_error: float
    decel: float
    tilt_mode: bool
    tau: float
    max_tilt: float
    thrust_max: float
    max_yaw_rate: float


class TickAvoidance(NamedTuple):
    """Algorithm 1's settings: on/off, radius r (m), bias, passes, repulsion, safe distance
    (m), prediction horizon (s)."""

    on: bool
    r: float
    bias: float
    passes: int
    repulsion: float
    r_safe: float
    predict: float


class TickOutput(NamedTuple):
    """Written in place: roll, pitch (rad), yaw rate (rad/s), thrust (N), velocity command
    (n, 3) m/s, setpoint (n, 3) m, cross-track error (m), avoiding, finished (path end)."""

    roll: np.ndarray
    pitch: np.ndarray
    yaw_rate: np.ndarray
    thrust: np.ndarray
    vcmd: np.ndarray
    sp: np.ndarray
    ect: np.ndarray
    avoiding: np.ndarray
    finished: np.ndarray


@njit(cache=True)
def control_tick(inp, paths, gains, mem, lim, avoid, out):  # pragma: no cover - compiled
    """One control tick for all drones (see controller.FleetController.step), from named groups
    of arrays (TickInput, TickPaths, TickGains, TickMemory, TickLimits, TickAvoidance,
    TickOutput). In place."""
    x, v, yaw, fly, blind, seen, x_seen, grow = inp
    kind, hold_pos, W, T, S, nseg, idx, use_path, ext_err, ext_sp, ext_ect = paths
    kp, ki, kd, ilim, vkp, vki, vilim, yaw_kp, mass = gains
    i_pos, i_vel, sat_v, sat_a, yaw_ref = mem
    dt, max_speed, max_speed_z, c_error, decel, tilt_mode, tau, max_tilt, thrust_max, max_yaw_rate = lim
    avoid_on, r, bias, passes, repulsion, r_safe, predict = avoid
    roll, pitch, yaw_rate, thrust, vcmd, sp, ect, avoiding, finished = out
    n = x.shape[0]
    err = np.zeros(3)
    vff = np.zeros(3)
    for i in range(n):
        roll[i] = pitch[i] = yaw_rate[i] = thrust[i] = 0.0
        vcmd[i, 0] = vcmd[i, 1] = vcmd[i, 2] = 0.0
        ect[i] = 0.0
        avoiding[i] = False
        finished[i] = False
        if not fly[i]:
            if blind[i]:
                thrust[i] = mass[i] * G
            for a in range(3):
                sp[i, a] = x[i, a]
            continue
        vff[0] = vff[1] = vff[2] = 0.0
        if kind[i] == 1:  # hold
            for a in range(3):
                err[a] = hold_pos[i, a] - x[i, a]
                sp[i, a] = hold_pos[i, a]
            ect[i] = np.sqrt(err[0] ** 2 + err[1] ** 2 + err[2] ** 2)
        elif use_path[i]:  # eq. 15 path following
            k = idx[i]
            for _ in range(8):  # pathfollow.advance_segments
                rem = 0.0
                for a in range(3):
                    rem += (W[i, k + 1, a] - x[i, a]) * T[i, k, a]
                if rem < c_error and k < nseg[i] - 1:
                    k += 1
                else:
                    break
            rem = 0.0
            for a in range(3):
                rem += (W[i, k + 1, a] - x[i, a]) * T[i, k, a]
            idx[i] = k
            along = 0.0
            for a in range(3):
                along -= (W[i, k, a] - x[i, a]) * T[i, k, a]
            for a in range(3):
                err[a] = W[i, k, a] - x[i, a] + along * T[i, k, a]
                sp[i, a] = x[i, a] + err[a]
            ect[i] = np.sqrt(err[0] ** 2 + err[1] ** 2 + err[2] ** 2)
            speed = S[i, k]
            if k == nseg[i] - 1:
                if decel > 0.0:
                    speed = min(speed, np.sqrt(2.0 * decel * max(rem, 0.0)))
                finished[i] = rem < c_error
            for a in range(3):
                vff[a] = speed * T[i, k, a]
        else:  # an Appendix C setpoint computed outside
            for a in range(3):
                err[a] = ext_err[i, a]
                sp[i, a] = ext_sp[i, a]
            ect[i] = ext_ect[i]
        for a in range(3):  # outer PID (position.pid)
            ip = i_pos[i, a]
            if not (sat_v[i, a] or sat_a[i, a]):
                ip += ki[i, a] * err[a] * dt
            ip = min(max(ip, -ilim[i, a]), ilim[i, a])
            i_pos[i, a] = ip
            vcmd[i, a] = vff[a] + kp[i, a] * err[a] + ip + kd[i, a] * (vff[a] - v[i, a])
        _clip_v(vcmd, sat_v, i, max_speed, max_speed_z)
    if avoid_on:  # flying drones avoid every drone the estimator sees (flying, landed, lost)
        avoid_kernel(x_seen, v, predict, vcmd, fly, seen, grow, r, bias, passes, repulsion, r_safe, avoiding)
        scratch = np.zeros((n, 3), dtype=np.bool_)  # re-clip; saturation flags stay from the first clip
        for i in range(n):
            if avoiding[i]:
                _clip_v(vcmd, scratch, i, max_speed, max_speed_z)
    acc = np.zeros(3)
    for i in range(n):
        if not fly[i]:
            continue
        for a in range(3):  # inner PI (velocity.velocity_loop)
            e = vcmd[i, a] - v[i, a]
            iv = i_vel[i, a]
            if not sat_a[i, a]:
                iv += vki[i, a] * e * dt
            iv = min(max(iv, -vilim[i, a]), vilim[i, a])
            i_vel[i, a] = iv
            acc[a] = vkp[i, a] * e + iv
        if tilt_mode:  # report IV-C1: the velocity command is the tilt
            acc[0] = vcmd[i, 0] / tau
            acc[1] = vcmd[i, 1] / tau
            i_vel[i, 0] = i_vel[i, 1] = 0.0
        c, s = np.cos(yaw[i]), np.sin(yaw[i])  # eq. 14, world -> body
        bx = c * acc[0] + s * acc[1]
        by = -s * acc[0] + c * acc[1]
        tx, ty = np.arctan2(bx, G), np.arctan2(by, G)
        mag = np.sqrt(tx * tx + ty * ty)
        tsat = mag > max_tilt
        if tsat:
            tx *= max_tilt / mag
            ty *= max_tilt / mag
        pitch[i] = tx
        roll[i] = -ty
        raw = mass[i] * (G + acc[2]) / (np.cos(roll[i]) * np.cos(pitch[i]))
        th = min(max(raw, 0.0), thrust_max)
        thrust[i] = th
        sat_a[i, 0] = sat_a[i, 1] = tsat
        sat_a[i, 2] = th != raw
        ye = yaw_ref[i] - yaw[i]
        ye = (ye + np.pi) % (2.0 * np.pi) - np.pi
        yaw_rate[i] = min(max(yaw_kp[i] * ye, -max_yaw_rate), max_yaw_rate)


@njit(cache=True)
def _clip_v(vcmd, sat_v, i, max_speed, max_speed_z):  # pragma: no cover - compiled
    sp = np.sqrt(vcmd[i, 0] ** 2 + vcmd[i, 1] ** 2)
    sxy = sp > max_speed
    if sxy:
        vcmd[i, 0] *= max_speed / sp
        vcmd[i, 1] *= max_speed / sp
    sat_v[i, 0] = sat_v[i, 1] = sxy
    sat_v[i, 2] = abs(vcmd[i, 2]) > max_speed_z
    vcmd[i, 2] = min(max(vcmd[i, 2], -max_speed_z), max_speed_z)
