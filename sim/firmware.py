"""Onboard firmware model (numba): what a Crazyflie does with the setpoints cflib sends.

Modelled after crazyflie-firmware (controller_pid.c, attitude_pid_controller.c,
position_controller_pid.c, power_distribution_quadrotor.c, motors.c, commander.c) with its
default gains (shared/reference/crazyflie.md). Internally SI axes (right-handed, z up,
positive pitch tilts thrust to +x): the firmware's nose-up pitch convention is a global
sign flip of the pitch loop and changes nothing else. Angles in the PID loops are in
degrees, as in the firmware, so the gains apply unchanged.

Per drone and firmware tick (500 Hz): setpoint watchdog, estimator, battery, position /
velocity controller (100 Hz, every 5th tick), attitude and rate PIDs, power distribution
with the firmware's thrust-preserving saturation, battery compensation.

Estimator: attitude and body rates are the true ones (a good IMU). Position and velocity
come from an onboard filter: velocity dead-reckons on the true acceleration plus a small
per-drone accelerometer bias, and each external pose (extpose) pulls position and velocity
towards the measurement (fixed-gain alpha-beta filter, alpha 0.3, beta 0.05). A drone that
has never received extpose is fed the truth plus mocap noise at the mocap rate instead,
so onboard setpoints work without a mocap loop; once extpose has been received this stops,
and when extpose stops arriving the estimate drifts as on the real drone.
"""
from __future__ import annotations

import math

from numba import njit

from sim.dynamics import rotor_force
from sim.params import P_CAP_AS, P_G, P_I_IDLE, P_I_PER_G, P_RINT

# firmware float state columns (fw[i, F_*])
(F_ROLL_I, F_PITCH_I, F_YAW_I, F_YAW_PREV, F_RR_I, F_RR_PREV, F_PR_I, F_PR_PREV, F_YR_I,
 F_YR_PREV, F_PX_I, F_PY_I, F_PZ_I, F_VX_I, F_VY_I, F_VZ_I, F_YAW_D, F_EP, _1, _2, F_EV, _3, _4,
 F_VPREV, _5, _6, F_BIAS, _7, _8, F_ROLL_D, F_PITCH_D, F_THR_D, F_SOC, F_VBAT, F_CURRENT,
 F_M, _9, _10, _11, F_NOTIFY_REMAIN, F_EXT, _12, _13) = range(43)
# controller gains, per drone, in the float state so parameters (`pid_attitude.*`, `pid_rate.*`,
# `posCtlPid.*`, `velCtlPid.*`) can change them at run time: fw[i, F_GAIN + G_*]
(G_ROLL_KP, G_ROLL_KI, G_ROLL_KD, G_PITCH_KP, G_PITCH_KI, G_PITCH_KD, G_YAW_KP, G_YAW_KI, G_YAW_KD,
 G_RR_KP, G_RR_KI, G_RR_KD, G_PR_KP, G_PR_KI, G_PR_KD, G_YR_KP, G_YR_KI, G_YR_KD,
 G_X_KP, G_X_KI, G_Y_KP, G_Y_KI, G_Z_KP, G_Z_KI, G_VX_KP, G_VX_KI, G_VY_KP, G_VY_KI, G_VZ_KP, G_VZ_KI,
 G_THRUST_BASE, G_THRUST_MIN, G_R_LIMIT, G_P_LIMIT, G_XY_VMAX, G_Z_VMAX) = range(36)
NG = 36
# firmware defaults (attitude_pid_controller.c, position_controller_pid.c, platform_defaults_cf2.h)
DEFAULT_GAINS = (6.0, 3.0, 0.0, 6.0, 3.0, 0.0, 6.0, 1.0, 0.35,
                 250.0, 500.0, 2.5, 250.0, 500.0, 2.5, 120.0, 16.7, 0.0,
                 2.0, 0.0, 2.0, 0.0, 2.0, 0.5, 25.0, 1.0, 25.0, 1.0, 25.0, 15.0,
                 36000.0, 20000.0, 20.0, 20.0, 1.0, 1.0)
F_GAIN = 43
NF = F_GAIN + NG
# firmware int state columns (fwi[i, I_*])
(I_STATE, I_MODE, I_LOCKED, I_CUTLOCK, I_LEVEL_SENT, I_EXT_FED, I_EXT_NEW, I_CRASHED,
 I_NOTIFIED, I_SP_STEP, I_NOTIFY_STEP, I_POS_FORCE, I_LOCK_WARNED) = range(13)
NI = 13
# onboard states (Telemetry.onboard_state strings in STATE_NAMES order)
S_LOCKED, S_READY, S_FLYING, S_LEVEL, S_CUT, S_CRASHED = range(6)
STATE_NAMES = ("locked", "ready", "flying", "watchdog_level", "watchdog_cut", "crashed")
S_MOTOR_FAULT = 6  # not a firmware state: what the status read-out reports for a failed motor
ONBOARD_NAMES = STATE_NAMES + ("motor_fault",)  # by onboard_codes' codes
# setpoint modes; sp[i] holds (roll deg, pitch deg, yaw rate deg/s CCW, thrust PWM) for ATT,
# (vx, vy, vz, yaw rate) for VEL, (body vx, body vy, yaw rate, z) for HOVER, (x, y, z, yaw deg) for POS
M_NONE, M_ATT, M_VEL, M_HOVER, M_POS, M_STOP = range(6)
# kernel event codes
E_CRASH_FLOOR, E_CRASH_DRONE, E_WD_LEVEL, E_WD_CUT, E_NOTIFY_STOP = 1, 2, 3, 4, 5

FW_RATE = 500  # attitude and rate loops, Hz (firmware ATTITUDE_RATE)
POS_DIV = 5  # position loop at 100 Hz (POSITION_RATE)
WD_LEVEL_S = 0.5  # COMMANDER_WDT_TIMEOUT_STABILIZE
WD_CUT_S = 2.0  # COMMANDER_WDT_TIMEOUT_SHUTDOWN
THRUST_BASE, THRUST_MIN, THRUST_SCALE = 36000.0, 20000.0, 1000.0
RP_LIMIT = 20.0  # deg, velocity controller roll/pitch limit
VEL_MAX, ZVEL_MAX = 1.0, 1.0  # m/s
EST_ALPHA, EST_KV = 0.3, 5.0  # alpha-beta filter, beta = EST_KV * 0.01 s = 0.05


@njit("float64(float64, float64, float64)", cache=True, error_model="numpy")
def _clamp(v, lo, hi):
    return lo if v < lo else (hi if v > hi else v)


# explicit signature: one compilation for every call site (column numbers would otherwise
# be typed as distinct integer literals and compile a specialisation each)
@njit("float64(float64[:, :], int64, int64, int64, float64, float64, float64, float64, float64, float64, float64)",
      cache=True, error_model="numpy")
def _pid(fw, i, ci, cp, err, kp, ki, kd, ilim, olim, dt):
    """crazyflie-firmware pid.c: kp e + ki integ(e) + kd de/dt, integral and output limits."""
    out = kp * err
    if cp >= 0:
        out += kd * (err - fw[i, cp]) / dt
        fw[i, cp] = err
    integ = _clamp(fw[i, ci] + err * dt, -ilim, ilim)
    fw[i, ci] = integ
    out += ki * integ
    if olim > 0.0:
        out = _clamp(out, -olim, olim)
    return out


@njit(cache=True, error_model="numpy", inline="always")
def _wrap180(a):
    while a > 180.0:
        a -= 360.0
    while a < -180.0:
        a += 360.0
    return a


@njit(cache=True, error_model="numpy")
def reset_pids(fw, i, yaw_deg):
    for c in range(F_ROLL_I, F_VZ_I + 1):
        fw[i, c] = 0.0
    fw[i, F_YAW_D] = yaw_deg
    fw[i, F_ROLL_D] = 0.0
    fw[i, F_PITCH_D] = 0.0
    fw[i, F_THR_D] = 0.0


@njit(cache=True, error_model="numpy", inline="always")
def ocv(soc):
    """Open-circuit voltage of a 1S LiPo vs state of charge (generic discharge curve)."""
    s = _clamp(soc, 0.0, 1.0) * 10.0
    j = min(int(s), 9)
    v0 = (3.0, 3.5, 3.62, 3.68, 3.73, 3.77, 3.82, 3.87, 3.94, 4.05, 4.2)
    return v0[j] + (v0[j + 1] - v0[j]) * (s - j)


@njit(cache=True, error_model="numpy", inline="always")
def compensate(pwm, vbat):
    """motors.c battery compensation: the PWM the motor really gets, capped once the
    battery cannot supply the voltage the command needs (-0.0006239 g^2 + 0.088 g volts)."""
    g = pwm / 65536.0 * 60.0
    need = -0.0006239 * g * g + 0.088 * g
    if need <= vbat:
        return pwm
    disc = 0.088 * 0.088 - 4.0 * 0.0006239 * max(vbat, 0.0)
    g_max = (0.088 - math.sqrt(max(disc, 0.0))) / (2.0 * 0.0006239)
    return g_max / 60.0 * 65536.0


@njit(cache=True, error_model="numpy")
def battery_update(fw, i, x, prm, health, drop, dt):
    """Drain the battery with the current the motors draw (Bitcraze thrust/current table)."""
    thrust = 0.0
    for j in range(4):
        thrust += health[i, j] * rotor_force(x[i, 13 + j], prm)
    current = prm[P_I_IDLE] + prm[P_I_PER_G] * thrust / prm[P_G] * 1000.0
    fw[i, F_SOC] = max(fw[i, F_SOC] - current * dt / prm[P_CAP_AS], 0.0)
    fw[i, F_CURRENT] = current
    fw[i, F_VBAT] = max(ocv(fw[i, F_SOC]) - current * prm[P_RINT] - drop[i], 0.0)


@njit(cache=True, error_model="numpy")
def estimator_update(fw, fwi, i, x, dt):
    """Onboard position/velocity estimate: IMU dead-reckoning plus extpose correction."""
    for a in range(3):
        dv = x[i, 3 + a] - fw[i, F_VPREV + a]
        fw[i, F_VPREV + a] = x[i, 3 + a]
        v_old = fw[i, F_EV + a]
        fw[i, F_EV + a] = v_old + dv + fw[i, F_BIAS + a] * dt
        fw[i, F_EP + a] += 0.5 * (v_old + fw[i, F_EV + a]) * dt
    if fwi[i, I_EXT_NEW] != 0:
        fwi[i, I_EXT_NEW] = 0
        for a in range(3):
            e = fw[i, F_EXT + a] - fw[i, F_EP + a]
            fw[i, F_EP + a] += EST_ALPHA * e
            fw[i, F_EV + a] += EST_KV * e


@njit(cache=True, error_model="numpy")
def position_controller(fw, fwi, i, sp, yaw_deg, dt):
    """position_controller_pid.c: position PID -> body velocity setpoint -> velocity PID ->
    roll, pitch (deg, SI signs) and thrust (PWM); written to F_ROLL_D, F_PITCH_D, F_THR_D.
    Gains and limits from fw[i, F_GAIN + G_*] (the posCtlPid / velCtlPid parameters)."""
    g = F_GAIN
    mode = fwi[i, I_MODE]
    cy = math.cos(math.radians(yaw_deg))
    sy = math.sin(math.radians(yaw_deg))
    ex, ey, ez = fw[i, F_EP], fw[i, F_EP + 1], fw[i, F_EP + 2]
    vxy_lim = fw[i, g + G_XY_VMAX] * 1.1
    vz_lim = max(fw[i, g + G_Z_VMAX], 0.5) * 1.1
    if mode == M_POS:
        bx = (sp[i, 0] - ex) * cy + (sp[i, 1] - ey) * sy
        by = -(sp[i, 0] - ex) * sy + (sp[i, 1] - ey) * cy
        vbx = _pid(fw, i, F_PX_I, -1, bx, fw[i, g + G_X_KP], fw[i, g + G_X_KI], 0.0, 5000.0, vxy_lim, dt)
        vby = _pid(fw, i, F_PY_I, -1, by, fw[i, g + G_Y_KP], fw[i, g + G_Y_KI], 0.0, 5000.0, vxy_lim, dt)
        vz = _pid(fw, i, F_PZ_I, -1, sp[i, 2] - ez, fw[i, g + G_Z_KP], fw[i, g + G_Z_KI], 0.0, 5000.0, vz_lim, dt)
    elif mode == M_VEL:
        vbx = sp[i, 0] * cy + sp[i, 1] * sy
        vby = -sp[i, 0] * sy + sp[i, 1] * cy
        vz = sp[i, 2]
    else:  # hover: body-frame velocity, absolute z
        vbx = sp[i, 0]
        vby = sp[i, 1]
        vz = _pid(fw, i, F_PZ_I, -1, sp[i, 3] - ez, fw[i, g + G_Z_KP], fw[i, g + G_Z_KI], 0.0, 5000.0, vz_lim, dt)
    evx, evy = fw[i, F_EV], fw[i, F_EV + 1]
    sbx = evx * cy + evy * sy
    sby = -evx * sy + evy * cy
    p_lim, r_lim = fw[i, g + G_P_LIMIT], fw[i, g + G_R_LIMIT]
    pitch = _pid(fw, i, F_VX_I, -1, vbx - sbx, fw[i, g + G_VX_KP], fw[i, g + G_VX_KI], 0.0, 5000.0, p_lim * 1.1, dt)
    roll = -_pid(fw, i, F_VY_I, -1, vby - sby, fw[i, g + G_VY_KP], fw[i, g + G_VY_KI], 0.0, 5000.0, r_lim * 1.1, dt)
    fw[i, F_PITCH_D] = _clamp(pitch, -p_lim, p_lim)
    fw[i, F_ROLL_D] = _clamp(roll, -r_lim, r_lim)
    traw = _pid(fw, i, F_VZ_I, -1, vz - fw[i, F_EV + 2], fw[i, g + G_VZ_KP], fw[i, g + G_VZ_KI], 0.0, 5000.0,
                65535.0 / 2.0 / THRUST_SCALE, dt)
    fw[i, F_THR_D] = _clamp(max(traw * THRUST_SCALE + fw[i, g + G_THRUST_BASE], fw[i, g + G_THRUST_MIN]), 0.0, 65535.0)


@njit(cache=True, error_model="numpy")
def attitude_rate_control(fw, i, x, roll_d, pitch_d, yaw_mode_abs, yaw_val, thrust, vbat, dt):
    """controller_pid.c attitude (6/3/0) and rate (250/500/2.5) loops, then
    power_distribution_quadrotor.c and motors.c compensation; motor PWMs into F_M..F_M+3."""
    qx, qy, qz, qw = x[i, 6], x[i, 7], x[i, 8], x[i, 9]
    roll = math.degrees(math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy)))
    pitch = math.degrees(math.asin(_clamp(2.0 * (qw * qy - qz * qx), -1.0, 1.0)))
    yaw = math.degrees(math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz)))
    if yaw_mode_abs:
        fw[i, F_YAW_D] = _wrap180(yaw_val)
    else:
        fw[i, F_YAW_D] = _wrap180(fw[i, F_YAW_D] + yaw_val * dt)
    g = F_GAIN
    rr_d = _pid(fw, i, F_ROLL_I, -1, roll_d - roll, fw[i, g + G_ROLL_KP], fw[i, g + G_ROLL_KI], 0.0, 20.0, 0.0, dt)
    pr_d = _pid(fw, i, F_PITCH_I, -1, pitch_d - pitch, fw[i, g + G_PITCH_KP], fw[i, g + G_PITCH_KI], 0.0, 20.0, 0.0, dt)
    yr_d = _pid(fw, i, F_YAW_I, F_YAW_PREV, _wrap180(fw[i, F_YAW_D] - yaw), fw[i, g + G_YAW_KP], fw[i, g + G_YAW_KI],
                fw[i, g + G_YAW_KD], 360.0, 0.0, dt)
    p, q, r = math.degrees(x[i, 10]), math.degrees(x[i, 11]), math.degrees(x[i, 12])
    ur = _clamp(_pid(fw, i, F_RR_I, F_RR_PREV, rr_d - p, fw[i, g + G_RR_KP], fw[i, g + G_RR_KI], fw[i, g + G_RR_KD],
                     33.3, 0.0, dt), -32767.0, 32767.0)
    up = _clamp(_pid(fw, i, F_PR_I, F_PR_PREV, pr_d - q, fw[i, g + G_PR_KP], fw[i, g + G_PR_KI], fw[i, g + G_PR_KD],
                     33.3, 0.0, dt), -32767.0, 32767.0)
    uy = _clamp(_pid(fw, i, F_YR_I, F_YR_PREV, yr_d - r, fw[i, g + G_YR_KP], fw[i, g + G_YR_KI], fw[i, g + G_YR_KD],
                     166.7, 0.0, dt), -32767.0, 32767.0)
    m1 = thrust - 0.5 * ur - 0.5 * up + uy
    m2 = thrust - 0.5 * ur + 0.5 * up - uy
    m3 = thrust + 0.5 * ur + 0.5 * up + uy
    m4 = thrust + 0.5 * ur - 0.5 * up - uy
    top = max(max(m1, m2), max(m3, m4))
    excess = top - 65535.0 if top > 65535.0 else 0.0
    for j in range(4):
        mj = m1 if j == 0 else (m2 if j == 1 else (m3 if j == 2 else m4))
        fw[i, F_M + j] = compensate(_clamp(mj - excess, 0.0, 65535.0), vbat)
    return yaw


# commander_receive results
R_OK, R_UNLOCKED, R_REFUSED, R_IGNORED = 0, 1, 2, 3


@njit(cache=True, error_model="numpy")
def commander_receive(fw, fwi, sp, i, mode, a, b, c, d, k):
    """Decode one streamed setpoint packet of drone i arriving at step k (crtp_commander_rpyt.c,
    crtp_commander_generic.c, commander.c). ATT: a, b, c, d = roll, pitch (deg, cflib signs),
    yaw rate (deg/s, cflib: CW positive, the RPYT decoder negates it), thrust (uint16);
    VEL: vx, vy, vz, yaw rate; HOVER: body vx, vy, yaw rate, z; POS: x, y, z, yaw (deg).
    Generic-commander yaw rates and yaw are CCW positive: the packet types 8/10 of protocol
    > 8 carry cflib's argument unchanged (cflib negated it itself for the legacy types 1/5).
    Returns R_* (R_UNLOCKED when this packet released the thrust lock)."""
    if fwi[i, I_CRASHED] != 0:
        return R_IGNORED
    result = R_OK
    if mode == M_ATT:
        thrust = min(max(int(d), 0), 65535)
        if thrust == 0 and fwi[i, I_LOCKED] != 0:
            fwi[i, I_LOCKED] = 0
            fwi[i, I_CUTLOCK] = 0
            fwi[i, I_LOCK_WARNED] = 0
            if fwi[i, I_STATE] == S_LOCKED or fwi[i, I_STATE] == S_CUT:
                fwi[i, I_STATE] = S_READY
            result = R_UNLOCKED
        if fwi[i, I_LOCKED] != 0:
            if thrust > 0 and fwi[i, I_LOCK_WARNED] == 0:
                fwi[i, I_LOCK_WARNED] = 1
                result = R_REFUSED
            thrust = 0
        sp[i, 0] = a
        sp[i, 1] = b
        sp[i, 2] = -c
        sp[i, 3] = 0.0 if thrust < 1000 else float(min(thrust, 60000))
    else:
        if fwi[i, I_CUTLOCK] != 0:
            return R_IGNORED
        if fwi[i, I_MODE] != M_VEL and fwi[i, I_MODE] != M_HOVER and fwi[i, I_MODE] != M_POS:
            fwi[i, I_POS_FORCE] = 1
        sp[i, 0] = a
        sp[i, 1] = b
        sp[i, 2] = c
        sp[i, 3] = d
    fwi[i, I_MODE] = mode
    fwi[i, I_SP_STEP] = k
    fwi[i, I_LEVEL_SENT] = 0
    fwi[i, I_NOTIFIED] = 0
    return result


P_STOP, P_NOTIFY, P_EXTPOSE = 5, 6, 7  # packet kinds besides the setpoint modes M_ATT..M_POS


@njit(cache=True, error_model="numpy")
def inbox_flush(fw, fwi, sp, packets, k, results):
    """Apply queued radio packets in arrival order at step k. packets[p] = (drone, kind, v0..v6):
    setpoints (kind = M_ATT..M_POS, v0..v3 as commander_receive), P_STOP, P_NOTIFY (v0 =
    remain_valid_ms), P_EXTPOSE (v0..v2 position). results[p] = R_* of each packet; returns
    how many packets had a result other than R_OK."""
    flagged = 0
    for p in range(packets.shape[0]):
        i = int(packets[p, 0])
        kind = int(packets[p, 1])
        results[p] = R_OK
        if kind <= M_POS:
            results[p] = commander_receive(fw, fwi, sp, i, kind, packets[p, 2], packets[p, 3],
                                           packets[p, 4], packets[p, 5], k)
        elif kind == P_STOP:
            # motors off now; the sim also re-engages the thrust lock (zero-thrust packet re-arms)
            if fwi[i, I_CRASHED] == 0:
                fwi[i, I_MODE] = M_STOP
                fwi[i, I_LOCKED] = 1
                fwi[i, I_LOCK_WARNED] = 0
                if fwi[i, I_STATE] != S_CUT:
                    fwi[i, I_STATE] = S_LOCKED
        elif kind == P_NOTIFY:
            if fwi[i, I_MODE] == M_NONE or fwi[i, I_MODE] == M_STOP:
                fwi[i, I_LOCKED] = 1
            else:
                fwi[i, I_NOTIFIED] = 1
                fwi[i, I_NOTIFY_STEP] = k
                fw[i, F_NOTIFY_REMAIN] = max(0.0, packets[p, 2]) / 1000.0
        else:
            for a in range(3):
                fw[i, F_EXT + a] = packets[p, 2 + a]
            fwi[i, I_EXT_NEW] = 1
            fwi[i, I_EXT_FED] = 1
        if results[p] != R_OK:
            flagged += 1
    return flagged


@njit("void(int64[:], float64[:, :], float64[:, :])", cache=True, error_model="numpy")
def attitude_packets(rows, rpyt, out):
    """The inbox rows of RPYT setpoints: out[p] = (rows[p], M_ATT, rpyt[p, 0..3], 0, 0, 0)
    (the packets `SimWorld.send_setpoint` queues one by one)."""
    for p in range(rows.shape[0]):
        out[p, 0] = rows[p]
        out[p, 1] = M_ATT
        for c in range(4):
            out[p, 2 + c] = rpyt[p, c]
        for c in range(6, 9):
            out[p, c] = 0.0


@njit("boolean(int64[:, :], boolean[:], int64[:])", cache=True, error_model="numpy")
def onboard_codes(fwi, motor_fault, codes):
    """Each drone's reported onboard state into codes (ONBOARD_NAMES): crashed over a motor fault
    over the firmware state. Returns whether any code changed."""
    changed = False
    for i in range(codes.shape[0]):
        c = fwi[i, I_STATE]
        if fwi[i, I_CRASHED] != 0:
            c = S_CRASHED
        elif motor_fault[i]:
            c = S_MOTOR_FAULT
        if codes[i] != c:
            codes[i] = c
            changed = True
    return changed
