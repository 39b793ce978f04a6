"""The compiled inner loop: many physics steps per call, firmware ticks inside (numba).

`run(...)` advances every drone from step k0 by `nsteps` fixed RK4 steps of 1/rate s
(sim/dynamics.py), running the firmware model (sim/firmware.py) at 500 Hz, ground contact
and drone-drone collision checks, and recording true poses into a ring buffer at the mocap
rate. State lives in arrays owned by `SimWorld`; events go to `ev` (step, drone, code, arg).
Controller gains are read per drone from the firmware state (`fw[i, F_GAIN + G_*]`).

numba's on-disk cache keys each function on its own file only: after changing a function of
sim/firmware.py or sim/dynamics.py that this kernel calls, edit this file too (or clear
`__pycache__`), else the cached kernel keeps the old code.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim.dynamics import NX, rk4_step, rotor_target
from sim.firmware import (
    E_CRASH_DRONE,
    E_CRASH_FLOOR,
    E_NOTIFY_STOP,
    E_WD_CUT,
    E_WD_LEVEL,
    F_EXT,
    F_M,
    F_NOTIFY_REMAIN,
    F_PITCH_D,
    F_ROLL_D,
    F_THR_D,
    F_VBAT,
    FW_RATE,
    I_CRASHED,
    I_CUTLOCK,
    I_EXT_FED,
    I_EXT_NEW,
    I_LEVEL_SENT,
    I_LOCKED,
    I_MODE,
    I_NOTIFIED,
    I_NOTIFY_STEP,
    I_POS_FORCE,
    I_SP_STEP,
    I_STATE,
    M_ATT,
    M_HOVER,
    M_NONE,
    M_POS,
    M_STOP,
    M_VEL,
    POS_DIV,
    S_CRASHED,
    S_CUT,
    S_FLYING,
    S_LEVEL,
    S_LOCKED,
    S_READY,
    WD_CUT_S,
    WD_LEVEL_S,
    attitude_rate_control,
    battery_update,
    estimator_update,
    position_controller,
    reset_pids,
)
from sim.params import P_COLL_D, P_CRASH_V

C_RING, C_EV, C_NOISE = 0, 1, 2  # counters[...]


@njit("void(int64[:, :], int64[:], int64, int64, int64, int64)", cache=True, error_model="numpy")
def _emit(ev, counters, k, i, code, arg):
    c = counters[C_EV]
    if c < ev.shape[0]:
        ev[c, 0] = k
        ev[c, 1] = i
        ev[c, 2] = code
        ev[c, 3] = arg
    counters[C_EV] = c + 1


@njit(cache=True, error_model="numpy")
def _crash(fw, fwi, i):
    fwi[i, I_CRASHED] = 1
    fwi[i, I_STATE] = S_CRASHED
    fwi[i, I_MODE] = M_NONE
    for m in range(4):
        fw[i, F_M + m] = 0.0


@njit(cache=True, error_model="numpy")
def _yaw_deg(x, i):
    qx, qy, qz, qw = x[i, 6], x[i, 7], x[i, 8], x[i, 9]
    return math.degrees(math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz)))


@njit(cache=True, error_model="numpy")
def _fw_tick(i, k, dt, x, fw, fwi, sp, prm, health, drop, pos_tick, ev, counters):
    """One 500 Hz firmware cycle of drone i (commander watchdog, estimator, controllers)."""
    dtf = 1.0 / FW_RATE
    if pos_tick:  # power management and the estimator's prediction run at 100 Hz (kalman PREDICT_RATE)
        battery_update(fw, i, x, prm, health, drop, dtf * POS_DIV)
        estimator_update(fw, fwi, i, x, dtf * POS_DIV)
    if fwi[i, I_CRASHED] != 0:
        for m in range(4):
            fw[i, F_M + m] = 0.0
        return
    mode = fwi[i, I_MODE]
    level = False
    if mode != M_NONE and mode != M_STOP:
        if fwi[i, I_NOTIFIED] != 0:
            if (k - fwi[i, I_NOTIFY_STEP]) * dt >= fw[i, F_NOTIFY_REMAIN] - 1e-12:
                mode = M_NONE
                fwi[i, I_LOCKED] = 1
                fwi[i, I_STATE] = S_LOCKED
                _emit(ev, counters, k, i, E_NOTIFY_STOP, 0)
        else:
            age = (k - fwi[i, I_SP_STEP]) * dt
            if age >= WD_CUT_S:
                mode = M_NONE
                fwi[i, I_LOCKED] = 1
                fwi[i, I_CUTLOCK] = 1
                fwi[i, I_STATE] = S_CUT
                _emit(ev, counters, k, i, E_WD_CUT, 0)
            elif age >= WD_LEVEL_S:
                level = True
                if fwi[i, I_LEVEL_SENT] == 0:
                    fwi[i, I_LEVEL_SENT] = 1
                    _emit(ev, counters, k, i, E_WD_LEVEL, 0)
        fwi[i, I_MODE] = mode
    yaw = _yaw_deg(x, i)
    thrust = 0.0
    roll_d = 0.0
    pitch_d = 0.0
    yaw_abs = False
    yaw_val = 0.0
    if mode == M_ATT:
        roll_d, pitch_d, yaw_val, thrust = sp[i, 0], sp[i, 1], sp[i, 2], sp[i, 3]
    elif mode == M_VEL or mode == M_HOVER or mode == M_POS:
        if pos_tick or fwi[i, I_POS_FORCE] != 0:
            fwi[i, I_POS_FORCE] = 0
            position_controller(fw, fwi, i, sp, yaw, 1.0 / (FW_RATE / POS_DIV))
        roll_d, pitch_d, thrust = fw[i, F_ROLL_D], fw[i, F_PITCH_D], fw[i, F_THR_D]
        if mode == M_POS:
            yaw_abs = True
            yaw_val = sp[i, 3]
        elif mode == M_VEL:
            yaw_val = sp[i, 3]
        else:
            yaw_val = sp[i, 2]
    if level:
        roll_d = 0.0
        pitch_d = 0.0
        yaw_abs = False
        yaw_val = 0.0
    if thrust <= 0.0:
        reset_pids(fw, i, yaw)
        for m in range(4):
            fw[i, F_M + m] = 0.0
        if fwi[i, I_STATE] == S_FLYING or fwi[i, I_STATE] == S_LEVEL:
            fwi[i, I_STATE] = S_READY
        return
    fwi[i, I_STATE] = S_LEVEL if level else S_FLYING
    attitude_rate_control(fw, i, x, roll_d, pitch_d, yaw_abs, yaw_val, thrust, fw[i, F_VBAT], dtf)


@njit(cache=True, error_model="numpy")
def _ground(i, k, x, fw, fwi, prm, ev, counters):
    """Floor at z = 0: a drone below it rests (level, still); landing too fast is a crash."""
    if x[i, 2] >= 0.0:
        return
    if fwi[i, I_CRASHED] == 0 and x[i, 5] < -prm[P_CRASH_V]:
        _crash(fw, fwi, i)
        _emit(ev, counters, k, i, E_CRASH_FLOOR, int(-x[i, 5] * 1000.0))
    yaw = math.radians(_yaw_deg(x, i))
    x[i, 2] = 0.0
    for j in range(3, 6):
        x[i, j] = 0.0
    for j in range(10, 13):
        x[i, j] = 0.0
    x[i, 6] = 0.0
    x[i, 7] = 0.0
    x[i, 8] = math.sin(0.5 * yaw)
    x[i, 9] = math.cos(0.5 * yaw)


@njit(cache=True, error_model="numpy")
def _collisions(k, x, fw, fwi, prm, ev, counters):
    n = x.shape[0]
    d2max = prm[P_COLL_D] * prm[P_COLL_D]
    for a in range(n):
        for b in range(a + 1, n):
            dx = x[a, 0] - x[b, 0]
            if dx * dx >= d2max:
                continue
            dy = x[a, 1] - x[b, 1]
            dz = x[a, 2] - x[b, 2]
            if dx * dx + dy * dy + dz * dz < d2max:
                if fwi[a, I_CRASHED] != 0 and fwi[b, I_CRASHED] != 0:
                    continue
                if fwi[a, I_CRASHED] == 0:
                    _crash(fw, fwi, a)
                    _emit(ev, counters, k, a, E_CRASH_DRONE, b)
                if fwi[b, I_CRASHED] == 0:
                    _crash(fw, fwi, b)
                    _emit(ev, counters, k, b, E_CRASH_DRONE, a)


@njit(cache=True, error_model="numpy")
def _firmware_all(k, dt, rate, x, fw, fwi, sp, prm, health, drop, ev, counters):
    pos_tick = ((k * FW_RATE) // rate) % POS_DIV == 0
    for i in range(x.shape[0]):
        _fw_tick(i, k, dt, x, fw, fwi, sp, prm, health, drop, pos_tick, ev, counters)
    if pos_tick:  # 100 Hz: at < 10 m/s closing speed no pair can pass through 0.1 m unseen
        _collisions(k, x, fw, fwi, prm, ev, counters)


@njit(cache=True, error_model="numpy")
def _physics_all(k, dt, x, fw, fwi, prm, health, wind, work, wt, ev, counters):
    for i in range(x.shape[0]):
        for m in range(4):
            wt[m] = rotor_target(fw[i, F_M + m], prm)
        rk4_step(x, i, dt, wt, health, wind, prm, work)
        if x[i, 2] < 0.0:
            _ground(i, k, x, fw, fwi, prm, ev, counters)


@njit(cache=True, error_model="numpy")
def _record(kk, x, fw, fwi, ring, ring_step, counters, noise):
    """Store the true poses of step kk in the ring; self-feed the never-extposed estimators."""
    n = x.shape[0]
    idx = counters[C_RING] % ring.shape[0]
    ring_step[idx] = kk
    for i in range(n):
        for j in range(3):
            ring[idx, i, j] = x[i, j]
        for j in range(4):
            ring[idx, i, 3 + j] = x[i, 6 + j]
    counters[C_RING] += 1
    nu = counters[C_NOISE]
    used = False
    for i in range(n):
        if fwi[i, I_EXT_FED] == 0 and nu < noise.shape[0]:
            for a in range(3):
                fw[i, F_EXT + a] = x[i, a] + noise[nu, i, a]
            fwi[i, I_EXT_NEW] = 1
            used = True
    if used:
        counters[C_NOISE] = nu + 1


@njit(cache=True, error_model="numpy")
def _frame_step(f, rate, mocap_rate):
    """First step kk with floor(kk * mocap_rate / rate) >= f."""
    kk = int(math.ceil(f * rate / mocap_rate))
    while math.floor(kk * mocap_rate / rate) < f:
        kk += 1
    while kk > 0 and math.floor((kk - 1) * mocap_rate / rate) >= f:
        kk -= 1
    return kk


@njit(cache=True, error_model="numpy")
def run(x, fw, fwi, sp, prm, health, drop, wind, k0, nsteps, rate, mocap_rate,
        ring, ring_step, counters, noise, ev):
    """Advance all drones by nsteps physics steps starting at global step k0. A mocap frame
    is recorded after step kk whenever floor(kk * mocap_rate / rate) increments; drones never
    fed extpose take noise[counters[C_NOISE]] (advanced per such frame). Returns the number
    of events written to ev (counted from 0 on each call)."""
    counters[C_EV] = 0
    dt = 1.0 / rate
    work = np.empty((8, NX))
    wt = np.empty(4)
    f = math.floor(k0 * mocap_rate / rate)
    next_frame = _frame_step(f + 1, rate, mocap_rate)
    for k in range(k0, k0 + nsteps):
        if (k * FW_RATE) % rate < FW_RATE:
            _firmware_all(k, dt, rate, x, fw, fwi, sp, prm, health, drop, ev, counters)
        _physics_all(k, dt, x, fw, fwi, prm, health, wind, work, wt, ev, counters)
        if k + 1 >= next_frame:
            _record(k + 1, x, fw, fwi, ring, ring_step, counters, noise)
            f += 1
            next_frame = _frame_step(f + 1, rate, mocap_rate)
    return counters[C_EV]


def frames_between(k0: int, k1: int, rate: int, mocap_rate: float) -> int:
    """How many mocap frames `run` records for steps k0..k1 (same rule as the kernel)."""
    return int(math.floor(k1 * mocap_rate / rate) - math.floor(k0 * mocap_rate / rate))

