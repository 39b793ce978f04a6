"""Test helper: the controller tick written with the readable numpy laws, to check the kernel."""
import numpy as np

from groundstation.control.attitude import accel_to_attitude, wrap_angle
from groundstation.control.avoidance import avoid
from groundstation.control.config import G
from groundstation.control.controller import HOLD, IDLE, PATH, AttitudeCommand
from groundstation.control.pathfollow import follow
from groundstation.control.reference.position import clip_velocity, position_loop
from groundstation.control.reference.velocity import tilt_as_velocity, velocity_loop


def reference_step(self, dt: float, est, active: np.ndarray):
    """FleetController.step composed from the numpy laws (the kernel must equal this)."""
    c, g, n = self.cfg, self._g, self.n
    active = np.asarray(active, dtype=bool)
    x_raw, v, yaw = est.position, est.velocity, est.yaw
    fly = active & est.valid & (self.kind != IDLE) & np.all(np.isfinite(x_raw), axis=1)
    x = np.where(fly[:, None], x_raw, 0.0)
    unset = np.isnan(self.yaw_ref) & fly
    self.yaw_ref[unset] = yaw[unset]

    err = np.zeros((n, 3))
    v_ff = np.zeros((n, 3))
    ect = np.zeros(n)
    sp = x.copy()
    hold = fly & (self.kind == HOLD)
    err[hold] = self.hold_pos[hold] - x[hold]
    sp[hold] = self.hold_pos[hold]
    ect[hold] = np.linalg.norm(err[hold], axis=1)
    sel = np.flatnonzero(fly & (self.kind == PATH))
    if len(sel):
        xs = x[sel]
        if c.path_method == "cross_track":
            idx, e, vf, finished = follow(xs, self._W[sel], self._T[sel], self._S[sel], self.idx[sel],
                                          self._nseg[sel], c.c_error, c.profile.decel)
            self.idx[sel] = idx
            err[sel], v_ff[sel] = e, vf
            sp[sel] = xs + e
            ect[sel] = np.linalg.norm(e, axis=1)
        else:
            s, ect[sel], finished = self._alternative(sel, xs)
            err[sel] = s - xs
            sp[sel] = s
        done = sel[finished]
        if len(done):
            self.kind[done] = HOLD
            self.hold_pos[done] = self._W[done, self._nwp[done] - 1]
            self.arriving[done] = True
    settle = self.arriving & fly & (np.linalg.norm(self.hold_pos - x, axis=1) < c.arrive_radius)
    self.arriving[settle] = False

    # outer loop: position / cross-track PID -> world velocity command
    freeze_p = self._sat_v | self._sat_a
    v_cmd, i_pos = position_loop(err, v_ff - v, v_ff, self.i_pos, g, dt, freeze_p)
    v_cmd, sat_v = clip_velocity(v_cmd, c.max_speed, c.max_speed_z)
    avoiding = np.zeros(n, dtype=bool)
    seen = fly | (est.valid & np.all(np.isfinite(x_raw), axis=1) & np.all(np.isfinite(v), axis=1))
    seen &= fly | (np.where(seen, x_raw[:, 2], 0.0) >= c.avoidance_floor_height)
    if c.avoidance and fly.any() and seen.sum() > 1:
        f = np.flatnonzero(seen)  # every seen drone is an obstacle; only flying ones avoid
        xs = np.where(fly[:, None], x, x_raw)[f]
        age = np.where(np.isfinite(est.pose_age), np.maximum(est.pose_age, 0.0), 0.0)[f]
        grow = np.minimum(c.avoidance_uncertainty_rate * age, c.avoidance_uncertainty_max)
        grow = grow + np.where(fly[f], 0.0, 0.5 * 9.81 * np.tan(c.max_tilt) * c.avoidance_predict ** 2)  # unsteered reach
        vf, mod = avoid(xs, v_cmd[f], c.avoidance_radius, fly[f], c.avoidance_bias,
                        c.avoidance_passes, c.avoidance_repulsion, c.avoidance_safe_distance, obstacles=np.ones(len(f), bool),
                        grow=grow, velocity=v[f], predict=c.avoidance_predict)
        v_cmd[f] = np.where(fly[f][:, None], vf, v_cmd[f])
        avoiding[f] = mod
        v_cmd, _ = clip_velocity(v_cmd, c.max_speed, c.max_speed_z)

    # inner loop by mode -> acceleration -> attitude
    accel, i_vel = velocity_loop(v_cmd, v, self.i_vel, g, dt, self._sat_a)
    if c.mode == "position":
        accel[:, :2] = tilt_as_velocity(v_cmd[:, :2], c.tilt_speed_tau)
        i_vel[:, :2] = 0.0
    roll, pitch, thrust, tilt_sat, thrust_sat = accel_to_attitude(accel, yaw, g["mass"], c.max_tilt,
                                                                  c.thrust_max)
    yaw_err = wrap_angle(np.where(np.isnan(self.yaw_ref), yaw, self.yaw_ref) - yaw)
    yaw_rate = np.clip(g["yaw_kp"] * yaw_err, -c.max_yaw_rate, c.max_yaw_rate)

    # commit state for flying drones only
    self.i_pos[fly], self.i_vel[fly] = i_pos[fly], i_vel[fly]
    self._sat_v[fly] = sat_v[fly]
    self._sat_a[fly] = np.stack((tilt_sat, tilt_sat, thrust_sat), axis=1)[fly]

    # drones that should fly but cannot see themselves: level at hover thrust
    blind = active & (self.kind != IDLE) & ~fly
    off = ~fly
    roll, pitch, yaw_rate = (np.where(off, 0.0, a) for a in (roll, pitch, yaw_rate))
    thrust = np.where(fly, thrust, np.where(blind, g["mass"] * G, 0.0))
    v_cmd[off] = 0.0
    return AttitudeCommand(roll, pitch, yaw_rate, thrust, v_cmd, sp, ect, avoiding, c.mode)
