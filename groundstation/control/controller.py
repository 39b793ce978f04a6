"""The fleet's individual-system controller (report IV-C/IV-D, Fig. 7), one `step` per tick.

Per drone a target: idle, hold (position control, IV-C1) or path (path following, IV-C2, or
an Appendix C alternative). Each tick, for every active drone with a valid estimate:

1. outer loop: PID on the position / cross-track error (+ the path's tangent speed) ->
   world velocity command, clipped to max_speed;
2. collision avoidance (Algorithm 1 in 3-D, with the tangential bias): active drones avoid every
   drone with a valid estimate in the air, flown or not (lost by radio and drifting), with a
   wider radius around estimates that coast without mocap;
3. inner loop by mode: `velocity` (recommendation VIII) PI on the velocity error -> accel;
   `position` (IV-C1 as printed) tilt = velocity command / (g tau); `onboard`: the velocity
   command is the output (`velocity_setpoint`), for the Crazyflie's own controller;
4. small-angle mapping with the yaw rotation of eq. (14) -> roll, pitch, thrust; P on yaw.

Active drones without a valid estimate get a level attitude at hover thrust (what the
firmware's watchdog would do); idle or inactive drones get zeros. Everything is arrays over
drones. The tick itself runs in the compiled kernel (kernel.control_tick), which does the
arithmetic of the numpy laws (pathfollow, position, velocity, avoidance, attitude) in one
pass, from the raw estimate (who flies and who is an obstacle are found per drone there,
kernel.fleet_view); the Appendix C selectors stay numpy. tests/control/test_kernel.py checks
the kernel against the laws composed in numpy (tests/control/reference_step.py).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.control import kernel
from groundstation.control.config import GAIN_FIELDS, ControlConfig, DroneGains, G
from groundstation.control.estimator import Estimate
from groundstation.control.pathfollow import dedupe_waypoints, pack_paths
from groundstation.control.profile import segment_speeds, waypoint_radii
from groundstation.control.reference import alternatives as alt

IDLE, HOLD, PATH = 0, 1, 2


@dataclass
class AttitudeCommand:
    """One tick's output for the fleet; arrays over drones, SI units."""

    roll: np.ndarray  # (n,) rad
    pitch: np.ndarray  # (n,) rad
    yaw_rate: np.ndarray  # (n,) rad/s, counter-clockwise
    thrust: np.ndarray  # (n,) N collective
    velocity_setpoint: np.ndarray  # (n, 3) world m/s (what `onboard` mode sends)
    position_setpoint: np.ndarray  # (n, 3) m: hold point, foot point on the path, or App. C setpoint
    cross_track_error: np.ndarray  # (n,) m: distance to the path (path), to the hold point (hold)
    avoiding: np.ndarray  # (n,) bool: collision avoidance changed the velocity command
    mode: str  # the control mode of the config: position | velocity | onboard


class FleetController:
    """Controller state for `n` drones; `gains[i]` overrides the config's gains for drone i."""

    def __init__(self, n: int, config: ControlConfig | None = None, gains: list[DroneGains] | None = None,
                 obstacles: list | None = None):
        self.cfg = config or ControlConfig()
        self.n = n
        if gains is not None and len(gains) != n:
            raise ValueError(f"gains: need {n} entries, got {len(gains)}")
        self._gain_rows = [self.cfg.resolve(gains[i] if gains else None) for i in range(n)]
        self._build_gains()
        self.kind = np.zeros(n, dtype=np.int8)
        self.hold_pos = np.zeros((n, 3))
        self.yaw_ref = np.full(n, np.nan)
        self.arriving = np.zeros(n, dtype=bool)
        self.idx = np.zeros(n, dtype=int)
        self._paths: list[np.ndarray] = [np.zeros((2, 3))] * n
        self._speeds: list[np.ndarray] = [np.ones(1)] * n
        self._radii: list[np.ndarray] = [waypoint_radii(self._paths[0])] * n  # per path, computed once
        self.i_pos = np.zeros((n, 3))
        self.i_vel = np.zeros((n, 3))
        self._sat_v = np.zeros((n, 3), dtype=bool)
        self._sat_a = np.zeros((n, 3), dtype=bool)
        self._lo, self._hi = alt.box_arrays(obstacles)
        self._ext_err = np.zeros((n, 3))  # Appendix C setpoints, computed in numpy (`_alternative`)
        self._ext_sp = np.zeros((n, 3))
        self._ext_ect = np.zeros(n)
        self._ext_fin = np.zeros(n, dtype=bool)
        self._out = kernel.TickOutput(roll=np.zeros(n), pitch=np.zeros(n), yaw_rate=np.zeros(n), thrust=np.zeros(n),
                                      vcmd=np.zeros((n, 3)), sp=np.zeros((n, 3)), ect=np.zeros(n),
                                      avoiding=np.zeros(n, dtype=bool), finished=np.zeros(n, dtype=bool))
        # the kernel's argument groups, built once (their arrays are updated in place, never rebound;
        # _repack rebuilds the paths' group): plain tuples, as numba types a NamedTuple of arrays
        # in Python, ~10 us a call
        self._k_out = tuple(self._out)
        self._k_mem = tuple(kernel.TickMemory(i_pos=self.i_pos, i_vel=self.i_vel, sat_v=self._sat_v,
                                              sat_a=self._sat_a, yaw_ref=self.yaw_ref))
        self._repack()
        self._build_limits()

    # ---- targets --------------------------------------------------------------------------
    def set_hold(self, i: int, position: np.ndarray, yaw: float | None = None) -> None:
        """Position control (IV-C1) at `position` (3,) m, yaw (rad; None keeps the current target)."""
        p = np.asarray(position, dtype=float).reshape(3)
        if not np.all(np.isfinite(p)):
            raise ValueError(f"set_hold: position must be finite, got {p}")
        self.kind[i] = HOLD
        self.hold_pos[i] = p
        self.arriving[i] = False
        if yaw is not None:
            self.yaw_ref[i] = float(yaw)

    def set_path(self, i: int, waypoints: np.ndarray, speeds: np.ndarray | None = None) -> None:
        """Follow `waypoints` (k, 3) at `speeds` (k-1,) m/s, or the curvature profile (eq. 16) if None."""
        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[1] != 3 or not np.all(np.isfinite(w)):
            raise ValueError(f"set_path: waypoints must be finite (k, 3), got shape {w.shape}")
        if speeds is not None:
            s = np.asarray(speeds, dtype=float)
            if s.shape != (len(w) - 1,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
                raise ValueError(f"set_path: speeds must be ({len(w) - 1},) positive, got {s.shape}")
            keep = np.ones(len(w), dtype=bool)
            keep[1:] = np.linalg.norm(np.diff(w, axis=0), axis=1) > 1e-9
            s = s[keep[1:]]
            w = w[keep]
        else:
            w = dedupe_waypoints(w)
            s = None
        if len(w) < 2:
            self.set_hold(i, w[-1])
            return
        radii = waypoint_radii(w)
        if s is None:
            s = segment_speeds(w, self.cfg.profile, radii)
        self._paths[i], self._speeds[i], self._radii[i] = w, s, radii
        self._pack_row(i)
        self.kind[i] = PATH
        self.idx[i] = 0
        self.arriving[i] = False

    def set_idle(self, i: int) -> None:
        """No control (motors off command); integrators cleared."""
        self.kind[i] = IDLE
        self.arriving[i] = False
        self.i_pos[i] = 0.0
        self.i_vel[i] = 0.0

    def set_gains(self, i: int, gains: DroneGains) -> None:
        """Change drone i's gains at run time (None fields keep the config's value)."""
        self._gain_rows[i] = self.cfg.resolve(gains)
        self._build_gains()

    def gains(self, i: int) -> DroneGains:
        return self._gain_rows[i]

    def path_speeds(self, i: int) -> np.ndarray:
        """Segment speeds (m/s) of drone i's current path (as given, or from the profile)."""
        return self._speeds[i].copy()

    def path_done(self) -> np.ndarray:
        """(n,) bool: not following a path and not still settling onto a path's end."""
        return (self.kind != PATH) & ~self.arriving

    # ---- internals ------------------------------------------------------------------------
    def _build_gains(self) -> None:
        rows = self._gain_rows
        col = {f: np.array([getattr(r, f) for r in rows], dtype=float) for f in GAIN_FIELDS}
        c = self.cfg
        xyz = lambda a, b: np.stack((a, a, b), axis=1)  # noqa: E731
        ones = np.ones(len(rows))
        tilt = c.mode == "position"  # the report's mode has its own xy gains (config.py)
        xy = (lambda name: col["tilt" + name]) if tilt else (lambda name: col["pos" + name])  # noqa: E731
        self._g = {
            "pos_kp": xyz(xy("_kp_xy"), col["pos_kp_z"]),
            "pos_ki": xyz(xy("_ki_xy"), col["pos_ki_z"]),
            "pos_kd": xyz(xy("_kd_xy"), col["pos_kd_z"]),
            "vel_kp": xyz(col["vel_kp_xy"], col["vel_kp_z"]),
            "vel_ki": xyz(col["vel_ki_xy"], col["vel_ki_z"]),
            "pos_ilim": xyz(ones * (c.tilt_i_limit_xy if tilt else c.pos_i_limit_xy), ones * c.pos_i_limit_z),
            "vel_ilim": xyz(ones * c.vel_i_limit_xy, ones * c.vel_i_limit_z),
            "yaw_kp": col["yaw_kp"],
            "mass": col["mass"],
        }
        g = self._g
        self._gains = tuple(kernel.TickGains(kp=g["pos_kp"], ki=g["pos_ki"], kd=g["pos_kd"], ilim=g["pos_ilim"],
                                             vkp=g["vel_kp"], vki=g["vel_ki"], vilim=g["vel_ilim"],
                                             yaw_kp=g["yaw_kp"], mass=g["mass"]))

    def _repack(self) -> None:
        """Every drone's path into the padded arrays the kernel reads (K = the longest path)."""
        K = max(len(w) for w in self._paths)
        self._W, self._T, _ = pack_paths(self._paths, K)
        self._S = np.ones((self.n, K - 1))
        self._R = np.full((self.n, K), np.inf)
        for j, (w, s) in enumerate(zip(self._paths, self._speeds)):
            self._S[j, : len(s)] = s
            self._R[j, : len(w)] = self._radii[j]
        self._nwp = np.array([len(w) for w in self._paths])
        self._nseg = self._nwp - 1
        self._build_paths()

    def _build_paths(self) -> None:
        self._k_paths = tuple(kernel.TickPaths(
            kind=self.kind, hold_pos=self.hold_pos, arriving=self.arriving, W=self._W, T=self._T, S=self._S,
            nseg=self._nseg, idx=self.idx, ext_err=self._ext_err, ext_sp=self._ext_sp, ext_ect=self._ext_ect,
            ext_fin=self._ext_fin))

    def _build_limits(self) -> None:
        """The config's scalars for the kernel (the config is frozen: once, or when replaced);
        as floats, so that one compiled kernel serves every config."""
        c = self._k_cfg = self.cfg
        f = float
        self._k_lim = tuple(kernel.TickLimits(
            max_speed=f(c.max_speed), max_speed_z=f(c.max_speed_z), cross_track=c.path_method == "cross_track",
            c_error=f(c.c_error), decel=f(c.profile.decel), arrive_radius=f(c.arrive_radius),
            tilt_mode=c.mode == "position", tau=f(c.tilt_speed_tau), max_tilt=f(c.max_tilt),
            thrust_max=f(c.thrust_max), max_yaw_rate=f(c.max_yaw_rate)))
        # reach of an unsteered neighbour over the avoidance horizon: 1/2 g tan(max_tilt) T^2
        self._drift = 0.5 * G * np.tan(c.max_tilt) * c.avoidance_predict ** 2
        self._k_avoid = tuple(kernel.TickAvoidance(
            on=bool(c.avoidance), r=f(c.avoidance_radius), bias=f(c.avoidance_bias), passes=int(c.avoidance_passes),
            repulsion=f(c.avoidance_repulsion), r_safe=f(c.avoidance_safe_distance), predict=f(c.avoidance_predict),
            grow_rate=f(c.avoidance_uncertainty_rate), grow_max=f(c.avoidance_uncertainty_max),
            floor=f(c.avoidance_floor_height), drift=f(self._drift)))

    def _pack_row(self, i: int) -> None:
        """Drone i's new path into the padded arrays (all of them only when it is the longest yet):
        a decision sending ten drones costs ten rows, not ten repacks of the fleet."""
        w, s = self._paths[i], self._speeds[i]
        K = self._W.shape[1]
        if len(w) > K:
            self._repack()
            return
        W, T, _ = pack_paths([w], K)
        self._W[i], self._T[i] = W[0], T[0]
        self._S[i] = 1.0
        self._S[i, : len(s)] = s
        self._R[i] = np.inf
        self._R[i, : len(w)] = self._radii[i]
        self._nwp[i] = len(w)
        self._nseg[i] = len(w) - 1

    def _alternative(self, sel: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Appendix C methods for drones `sel`: (setpoint (m, 3), cross-track (m,), finished (m,))."""
        c = self.cfg
        W, nwp, cur = self._W[sel], self._nwp[sel], self.idx[sel]
        m = np.arange(len(sel))
        if c.path_method == "radius":
            cur = alt.radius_select(x, W, nwp, cur, c.follow_radius)
        elif c.path_method == "line_of_sight":
            cur = alt.line_of_sight_select(x, W, nwp, cur, c.los_reach, self._lo, self._hi)
        else:  # error_radius, curvature_lengthened
            cur = alt.error_radius_select(x, W, nwp, cur, c.follow_radius)
        self.idx[sel] = cur
        target = W[m, cur]
        if c.path_method == "curvature_lengthened":
            sp = alt.lengthened_setpoint(x, target, self._R[sel][m, cur], c.lengthen_k, c.lengthen_r_sharp)
        else:
            sp = target
        a = W[m, np.maximum(cur - 1, 0)]
        d = target - a
        t = np.clip(np.sum((x - a) * d, axis=1) / np.maximum(np.sum(d * d, axis=1), 1e-12), 0.0, 1.0)
        ect = np.linalg.norm(x - (a + t[:, None] * d), axis=1)
        end = W[m, nwp - 1]
        finished = (cur == nwp - 1) & (np.linalg.norm(end - x, axis=1) < c.arrive_radius)
        return sp, ect, finished

    # ---- the tick -------------------------------------------------------------------------
    def step(self, dt: float, est: Estimate, active: np.ndarray) -> AttitudeCommand:
        """Compute this tick's command for every drone from the fleet estimate.

        Who is controlled, and who is an obstacle (found per drone in kernel.fleet_view): an
        active, not idle drone with a valid finite estimate flies; an active, not idle drone
        without one flies blind (level, hover thrust). Avoidance obstacles are every drone with a
        valid estimate, flown or not (a drone lost by radio still flies for a while), except
        unflown ones lying on the floor (below avoidance_floor_height); their radius grows with
        the age of a coasting estimate, and, for a neighbour nobody steers (link lost: the
        firmware holds its last attitude for 0.5 s, so it may accelerate at up to
        g tan(max_tilt)), by the reach over the prediction horizon (`_drift`).
        """
        c = self.cfg
        if c is not self._k_cfg:
            self._build_limits()
        f64, one, three = np.float64, (self.n,), (self.n, 3)
        x = _rows(est.position, f64, three)
        active = _rows(active, bool, one)
        inp = (x, _rows(est.velocity, f64, three), _rows(est.yaw, f64, one), _rows(est.valid, bool, one),
               _rows(est.pose_age, f64, one), active)
        if c.path_method != "cross_track":  # Appendix C: the setpoints of drones on a path, in numpy
            fly = active & inp[3] & (self.kind != IDLE) & np.all(np.isfinite(x), axis=1)
            sel = (fly & (self.kind == PATH)).nonzero()[0]
            if len(sel):
                xs = x[sel]
                s, self._ext_ect[sel], self._ext_fin[sel] = self._alternative(sel, xs)
                self._ext_err[sel] = s - xs
                self._ext_sp[sel] = s
        kernel.control_tick(float(dt), inp, self._k_paths, self._gains, self._k_mem, self._k_lim, self._k_avoid,
                            self._k_out)
        o = self._out
        return AttitudeCommand(o.roll.copy(), o.pitch.copy(), o.yaw_rate.copy(), o.thrust.copy(), o.vcmd.copy(),
                               o.sp.copy(), o.ect.copy(), o.avoiding.copy(), c.mode)


def _rows(a, dtype, shape: tuple[int, ...]) -> np.ndarray:
    """`a` as a C-contiguous array of `shape` for the kernel (which reads it unchecked):
    as it is if it already is one, else converted or broadcast (ValueError if it cannot be)."""
    a = np.ascontiguousarray(a, dtype=dtype)
    return a if a.shape == shape else np.ascontiguousarray(np.broadcast_to(a, shape))
