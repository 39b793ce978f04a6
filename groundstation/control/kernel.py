"""Compiled (numba) fast path of one tick: the Kalman step and the control law for all drones.

The laws live, readable and unit-tested, in estimator.py (filterpy-equivalent KF),
pathfollow.py (eq. 15), position.py / velocity.py (PID, anti-windup), avoidance.py
(Algorithm 1 + bias) and attitude.py (eq. 14, small-angle model). These kernels do exactly
the same arithmetic in one pass per drone, because ~150 small numpy calls per tick cost
~1 ms for 50 drones while the compiled loop costs microseconds. That includes the masks (who
flies, who is an obstacle, fleet_view) and the bookkeeping of finished paths: each numpy call
on a small array costs microseconds, so a tick is one call per kernel. Numba types a
NamedTuple of arrays in Python (~10 us a call), so the groups are passed as plain tuples, laid
out as the NamedTuples below say. Tests check the kernels against the numpy laws on random
fleets (tests/control/test_kernel.py).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from groundstation.control.avoidance import avoid_kernel

G = 9.81
ST_NONE, ST_ACCEPT, ST_REJECT, ST_REACQUIRE, ST_INIT = 0, 1, 2, 3, 4


@njit(cache=True)
def kf_tick(x, P, z, yaw_z, yaw, dt, Q, R, seen, last_accept, reject_count, t, gate_margin, max_accel,
            reacquire_after, status, jump_out, gate_out, max_pose_age, est):  # pragma: no cover - compiled
    """Predict every filter by dt, then gate and fuse the poses z (NaN rows: none), take the yaws
    yaw_z (NaN: none) of drones seen with a pose this tick into yaw, and write the estimate at t
    into est = (pos, vel, yaw, valid, age) (kf_estimate). In place; returns the number of poses
    rejected or reacquired (status ST_REJECT, ST_REACQUIRE)."""
    for i in range(x.shape[0]):
        _kf_step(x, P, z, i, dt, Q, R, seen, last_accept, reject_count, t, gate_margin, max_accel,
                 reacquire_after, status, jump_out, gate_out)
    bad = 0
    for i in range(x.shape[0]):
        if status[i] >= ST_REJECT:
            bad += 1
        if seen[i] and np.isfinite(yaw_z[i]) and np.isfinite(z[i, 0]) and np.isfinite(z[i, 1]) \
                and np.isfinite(z[i, 2]):
            yaw[i] = yaw_z[i]
    pos, vel, yaw_out, valid, age = est
    kf_estimate(x, seen, last_accept, yaw, t, max_pose_age, pos, vel, yaw_out, valid, age)
    return bad


@njit(cache=True)
def kf_estimate(x, seen, last_accept, yaw, t, max_pose_age, pos, vel, yaw_out, valid, age):  # pragma: no cover
    """The estimate at time t into pos, vel (n, 3), yaw_out, valid, age (n,): the filters' state
    for drones seen (else NaN position, zero velocity, infinite age); valid if seen and the
    last accepted pose is at most max_pose_age old."""
    for i in range(x.shape[0]):
        s = seen[i]
        a = t - last_accept[i] if s else np.inf
        for k in range(3):
            pos[i, k] = x[i, k, 0] if s else np.nan
            vel[i, k] = x[i, k, 1] if s else 0.0
        yaw_out[i] = yaw[i]
        valid[i] = s and a <= max_pose_age
        age[i] = a


@njit(cache=True, inline="always")
def _kf_step(x, P, z, i, dt, Q, R, seen, last_accept, reject_count, t, gate_margin, max_accel, reacquire_after,
             status, jump_out, gate_out):  # pragma: no cover - compiled
    """Filter i: predict by dt, then gate and fuse its pose z[i] if it has one."""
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
        return
    if not seen[i]:
        _kf_reset(x, P, z, i, R, seen, last_accept, reject_count, t)
        status[i] = ST_INIT
        return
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
        return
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


@njit(cache=True)
def quat_yaw(q, out):  # pragma: no cover - compiled
    """Yaw (rad) of quaternions q (n, 4), (x, y, z, w) order, ZYX convention, into out (n,):
    the arithmetic of estimator.yaw_from_quaternion."""
    for i in range(q.shape[0]):
        x, y, z, w = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        out[i] = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class TickInput(NamedTuple):
    """This tick's estimate of the fleet (n drones), as the estimator gives it: positions (n, 3) m
    (NaN: none), velocities (n, 3) m/s, yaw (n,) rad, `valid` (n,) bool, pose age (n,) s (inf:
    never); and `active` (n,) bool, the drones in the air. From these the kernel finds who flies
    under control, who flies blind (hover thrust) and who is an avoidance obstacle, with its
    radius grown for a coasting or unsteered estimate (see controller.FleetController.step)."""

    x: np.ndarray
    v: np.ndarray
    yaw: np.ndarray
    valid: np.ndarray
    age: np.ndarray
    active: np.ndarray


class TickPaths(NamedTuple):
    """What each drone follows: `kind` (0 idle, 1 hold at `hold_pos`, 2 path), `arriving`
    (settling onto a path's end), packed paths (waypoints W (n, K, 3), unit tangents T, segment
    speeds S (n, K-1) m/s, segment counts `nseg`, current segment `idx`), and, for the Appendix C
    methods, the setpoint computed outside (`ext_err`, `ext_sp`, `ext_ect`, `ext_fin`: finished).
    Updated in place: idx advances; a finished path becomes a hold at its end, arriving."""

    kind: np.ndarray
    hold_pos: np.ndarray
    arriving: np.ndarray
    W: np.ndarray
    T: np.ndarray
    S: np.ndarray
    nseg: np.ndarray
    idx: np.ndarray
    ext_err: np.ndarray
    ext_sp: np.ndarray
    ext_ect: np.ndarray
    ext_fin: np.ndarray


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
    """Scalars of the law (SI): speed limits (m/s), path following by eq. 15 (`cross_track`, else
    an Appendix C setpoint) with its switching distance `c_error` and end deceleration `decel`
    (m/s^2), the radius that ends the settling onto a path's end (m), tilt mode with its speed
    constant `tau` (s), tilt (rad), thrust (N) and yaw-rate (rad/s) limits."""

    max_speed: float
    max_speed_z: float
    cross_track: bool
    c_error: float
    decel: float
    arrive_radius: float
    tilt_mode: bool
    tau: float
    max_tilt: float
    thrust_max: float
    max_yaw_rate: float


class TickAvoidance(NamedTuple):
    """Algorithm 1's settings: on/off, radius r (m), bias, passes, repulsion, safe distance
    (m), prediction horizon (s); and who is an obstacle: radius growth rate (m/s) of a coasting
    estimate and its cap (m), the height (m) below which an unflown drone lies on the floor (no
    obstacle), the reach (m) of an unsteered neighbour over the horizon."""

    on: bool
    r: float
    bias: float
    passes: int
    repulsion: float
    r_safe: float
    predict: float
    grow_rate: float
    grow_max: float
    floor: float
    drift: float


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


@njit(cache=True, inline="always")
def _finite3(a, i):  # pragma: no cover - compiled
    return np.isfinite(a[i, 0]) and np.isfinite(a[i, 1]) and np.isfinite(a[i, 2])


@njit(cache=True)
def fleet_view(inp, kind, avoid, fly, seen, grow):  # pragma: no cover - compiled
    """Who flies and who is an obstacle (controller.FleetController.step), into fly, seen (n,)
    bool and grow (n,) m; returns (number flying, number of obstacles).

    Flown: active, not idle, valid finite estimate. Obstacle: flown, or a valid finite estimate
    (position and velocity) of a drone not flown, unless it lies on the floor. Radius growth:
    `grow_rate` * pose age, capped at `grow_max` (coasting estimate), plus `drift` for an
    obstacle not flown (nobody steers it; report VIII, avoidance.py)."""
    x, v, yaw, valid, age, active = inp
    grow_rate, grow_max, floor, drift = avoid[7], avoid[8], avoid[9], avoid[10]
    nfly = nseen = 0
    for i in range(x.shape[0]):
        fin = _finite3(x, i)
        f = active[i] and valid[i] and kind[i] != 0 and fin
        s = f or (valid[i] and fin and _finite3(v, i))
        g = 0.0
        if s:
            if np.isfinite(age[i]):
                g = min(grow_rate * max(age[i], 0.0), grow_max)
            if not f:
                s = x[i, 2] >= floor
                if s:
                    g += drift
        fly[i], seen[i], grow[i] = f, s, g
        if f:
            nfly += 1
        if s:
            nseen += 1
    return nfly, nseen


@njit(cache=True)
def control_tick(dt, inp, paths, gains, mem, lim, avoid, out):  # pragma: no cover - compiled
    """One control tick of dt (s) for all drones (see controller.FleetController.step), from
    named groups of arrays (TickInput, TickPaths, TickGains, TickMemory, TickLimits,
    TickAvoidance, TickOutput), passed as plain tuples. In place."""
    x, v, yaw, valid, age, active = inp
    kind, hold_pos, arriving, W, T, S, nseg, idx, ext_err, ext_sp, ext_ect, ext_fin = paths
    kp, ki, kd, ilim, vkp, vki, vilim, yaw_kp, mass = gains
    i_pos, i_vel, sat_v, sat_a, yaw_ref = mem
    max_speed, max_speed_z, cross_track, c_error, decel, arrive_radius, tilt_mode, tau, max_tilt, thrust_max, \
        max_yaw_rate = lim
    avoid_on, r, bias, passes, repulsion, r_safe, predict = avoid[0], avoid[1], avoid[2], avoid[3], avoid[4], \
        avoid[5], avoid[6]
    roll, pitch, yaw_rate, thrust, vcmd, sp, ect, avoiding, finished = out
    n = x.shape[0]
    fly = np.empty(n, dtype=np.bool_)
    seen = np.empty(n, dtype=np.bool_)
    grow = np.empty(n)
    nfly, nseen = fleet_view(inp, kind, avoid, fly, seen, grow)
    err = np.zeros(3)
    vff = np.zeros(3)
    for i in range(n):
        roll[i] = pitch[i] = yaw_rate[i] = thrust[i] = 0.0
        vcmd[i, 0] = vcmd[i, 1] = vcmd[i, 2] = 0.0
        ect[i] = 0.0
        avoiding[i] = False
        finished[i] = False
        if not fly[i]:
            if active[i] and kind[i] != 0:  # blind: level at hover thrust
                thrust[i] = mass[i] * G
            sp[i, 0] = sp[i, 1] = sp[i, 2] = 0.0
            continue
        if np.isnan(yaw_ref[i]):  # no yaw target yet: keep the current heading
            yaw_ref[i] = yaw[i]
        vff[0] = vff[1] = vff[2] = 0.0
        if kind[i] == 1:  # hold
            for a in range(3):
                err[a] = hold_pos[i, a] - x[i, a]
                sp[i, a] = hold_pos[i, a]
            ect[i] = np.sqrt(err[0] ** 2 + err[1] ** 2 + err[2] ** 2)
        elif cross_track:  # eq. 15 path following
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
            finished[i] = ext_fin[i]
        for a in range(3):  # outer PID (position.pid)
            ip = i_pos[i, a]
            if not (sat_v[i, a] or sat_a[i, a]):
                ip += ki[i, a] * err[a] * dt
            ip = min(max(ip, -ilim[i, a]), ilim[i, a])
            i_pos[i, a] = ip
            vcmd[i, a] = vff[a] + kp[i, a] * err[a] + ip + kd[i, a] * (vff[a] - v[i, a])
        _clip_v(vcmd, sat_v, i, max_speed, max_speed_z)
    if avoid_on and nfly > 0 and nseen > 1:  # flying drones avoid every drone seen (flying, lost)
        # positions are read only for drones seen (avoid_kernel skips the others)
        avoid_kernel(x, v, predict, vcmd, fly, seen, grow, r, bias, passes, repulsion, r_safe, avoiding)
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
        if finished[i]:  # path end reached: hold there, settling
            kind[i] = 1
            k = nseg[i]
            hold_pos[i, 0], hold_pos[i, 1], hold_pos[i, 2] = W[i, k, 0], W[i, k, 1], W[i, k, 2]
            arriving[i] = True
        if arriving[i]:  # settled once within arrive_radius of the hold point
            d0, d1, d2 = hold_pos[i, 0] - x[i, 0], hold_pos[i, 1] - x[i, 1], hold_pos[i, 2] - x[i, 2]
            if np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) < arrive_radius:
                arriving[i] = False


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
