"""Geofence failsafe: arena walls and ceiling shrunk by a margin, obstacles grown by it.

Two checks, both vectorised: (1) a path check the fleet applies to every path before it
accepts it (`Fleet.path_checks`): the path is sampled every `sample_step` m and refused,
with the point where it leaves the fence, so the command is answered with the reason and
never flown; (2) each tick the stopping point of every flying drone
(p + v*latency + v|v|/(2*brake_decel)) must stay inside: if not, the drone is stopped at once
(it holds where it is, the failsafe holds it), held for `hold_time`, then, if it is outside
the fence, flown to the nearest point 5 cm inside it, and released once there or 2.5 cm
inside (another drone may hover at that very point). The floor is not fenced
(take-off and landing cross it).
"""
from __future__ import annotations

import copy

import numpy as np
from numba import njit

from groundstation.core.errors import UserError
from groundstation.loop.fleet import Fleet
from groundstation.loop.statemachine import AIRBORNE, STEADY, State, TransitionError
from groundstation.safety.config import GeofenceConfig
from groundstation.safety.hooks import Failsafe, SafetyHooks, state_table

NONE, HOLD, RETURN = 0, 1, 2
ARRIVED = 0.10  # m
RETURN_INSIDE = 0.025  # m: a returning drone this far inside the fence is released (the point is 0.05 m in)
EXEMPT = ("land", "takeoff")  # path purposes that cross the floor or are checked by the fleet


def outside_fence(points: np.ndarray, size: np.ndarray, ceiling: float, margin: float, arena) -> np.ndarray:
    """(m,) True where a point (m, 3) is outside the fence (walls/ceiling - margin, obstacles + margin)."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    inside = np.all((p[:, :2] >= margin) & (p[:, :2] <= size[:2] - margin), axis=1) & (p[:, 2] <= ceiling - margin)
    if arena.obstacles:
        inside &= ~arena.in_obstacle(p[:, : arena.dim], margin)
    return ~inside | ~np.all(np.isfinite(p), axis=1)


def stopping_points(pos: np.ndarray, vel: np.ndarray, brake: float, latency: float) -> np.ndarray:
    """Where drones moving at `vel` come to rest after `latency` s and braking at `brake` m/s^2."""
    speed = np.linalg.norm(vel, axis=-1, keepdims=True)
    return pos + vel * latency + vel * speed / (2.0 * brake)


def nearest_inside(p: np.ndarray, size: np.ndarray, ceiling: float, margin: float, arena, extra: float = 0.05) -> np.ndarray:
    """The closest point to p (3,) that is inside the fence by `extra` m (grid search as fallback)."""
    m = margin + extra
    q = np.asarray(p, dtype=float).copy()
    q[:2] = np.clip(q[:2], m, size[:2] - m)
    q[2] = min(max(q[2], 0.3), ceiling - m)
    for box in arena.obstacles:  # push out of a grown box along the axis of least penetration
        lo, hi = np.asarray(box.min) - m, np.asarray(box.max) + m
        d = arena.dim
        if np.all((q[:d] >= lo) & (q[:d] <= hi)):
            pen = np.concatenate((q[:d] - lo, hi - q[:d]))
            a = int(np.argmin(pen))
            q[a % d] = lo[a % d] if a < d else hi[a % d]
    if not outside_fence(q, size, ceiling, margin, arena)[0]:
        return q
    cells = arena.centres
    pts = np.column_stack((cells[:, :2], np.full(len(cells), q[2]))) if arena.dim == 2 else cells.copy()
    ok = ~outside_fence(pts, size, ceiling, m, arena)
    if not ok.any():
        raise UserError("geofence: no free point inside the fence (margin too large for this arena)")
    cand = pts[ok]
    return cand[np.argmin(np.linalg.norm(cand - p, axis=1))]


@njit(cache=True)
def _outside(p, lo, hi_x, hi_y, top, box_lo, box_hi):  # pragma: no cover
    """`outside_fence` of one point p (3,); boxes (k, dim) grown by the margin already."""
    if not (np.isfinite(p[0]) and np.isfinite(p[1]) and np.isfinite(p[2])):
        return True
    if not (p[0] >= lo and p[1] >= lo and p[0] <= hi_x and p[1] <= hi_y and p[2] <= top):
        return True
    for b in range(box_lo.shape[0]):
        hit = True
        for a in range(box_lo.shape[1]):
            hit = hit and p[a] >= box_lo[b, a] and p[a] <= box_hi[b, a]
        if hit:
            return True
    return False


@njit(cache=True)
def geofence_kernel(codes, steady, valid, pos, vel, targets, on_path, xte, tol, phase, lo, hi_x, hi_y, top, box_lo,
                    box_hi, latency, brake2, breach, stop):  # pragma: no cover
    """`breach` = steady, valid, not in the failsafe, not tracking (when `on_path`: cross-track
    error <= `tol` to a target inside) and stopping point (`stopping_points`, into `stop`)
    outside the fence (walls lo..hi, ceiling `top`, grown boxes). Returns (breaches, drones in
    the failsafe)."""
    breaches = 0
    active = 0
    for i in range(codes.size):
        breach[i] = False
        if phase[i] != NONE:
            active += 1
            continue
        if not (steady[codes[i]] and valid[i]):
            continue
        if on_path and xte[i] <= tol and not _outside(targets[i], lo, hi_x, hi_y, top, box_lo, box_hi):
            continue
        speed = np.sqrt(vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1] + vel[i, 2] * vel[i, 2])
        for a in range(3):
            stop[i, a] = pos[i, a] + vel[i, a] * latency + vel[i, a] * speed / brake2
        if _outside(stop[i], lo, hi_x, hi_y, top, box_lo, box_hi):
            breach[i] = True
            breaches += 1
    return breaches, active


@njit(cache=True)
def path_exit_kernel(w, step, lo, hi_x, hi_y, top, box_lo, box_hi, at):  # pragma: no cover
    """Where a polyline w (k, 3), sampled every `step` m along each segment (both ends included), first leaves the fence
    after having been inside it (a path that starts outside, where the drone is now, and goes in
    is not refused for that; one that never comes inside is, at its first point). True and the
    point in `at` (3,), or False."""
    k = w.shape[0]
    been_in, first_out = False, False
    p = np.empty(3)
    for s in range(max(k - 1, 0) + 1):
        last = s == k - 1 or k < 2
        c = 1
        if not last:
            d2 = 0.0
            for a in range(3):
                d2 += (w[s + 1, a] - w[s, a]) ** 2
            c = max(1, int(np.ceil(np.sqrt(d2) / step)))
        for j in range(c):
            for a in range(3):
                p[a] = w[s, a] if last else w[s, a] + (w[s + 1, a] - w[s, a]) * (j / c)
            if _outside(p, lo, hi_x, hi_y, top, box_lo, box_hi):
                if been_in:
                    at[:] = p
                    return True
                if not first_out:
                    first_out = True
                    at[:] = p
            else:
                been_in = True
        if last and k >= 2:
            break
    return first_out and not been_in


class GeofenceFailsafe(Failsafe):
    kind = "geofence"

    def __init__(self, fleet: Fleet, hooks: SafetyHooks, cfg: GeofenceConfig) -> None:
        super().__init__(fleet, hooks)
        self.cfg = cfg
        a = fleet.cfg.arena
        self.size = np.array(list(a.size[:2]) + [fleet.cfg.ceiling], dtype=float)
        self.ceiling = float(fleet.cfg.ceiling)
        self.phase = np.zeros(self.n, dtype=int)
        self.t0 = np.zeros(self.n)
        self.goal = np.zeros((self.n, 3))
        self._steady = state_table(STEADY)
        self._breach, self._stop_at = np.zeros(self.n, dtype=bool), np.zeros((self.n, 3))
        self._fence: tuple = ()  # (arena, its obstacles, grown box minima, maxima) for the kernel
        fleet.path_checks.append(self.check_path)
        self._exit(np.zeros((2, 3)), np.empty(3))  # the kernel compiled/loaded now, not at the mission's first path

    def check_path(self, i: int, waypoints: np.ndarray, purpose: str, source: str) -> str | None:
        """Fleet path check: where the path leaves the fence, or None. Take-off and landing
        paths (they cross the floor) and this failsafe's own way back inside are exempt."""
        wps = np.asarray(waypoints, dtype=float).reshape(-1, 3)
        top = self.ceiling - self.cfg.margin
        if purpose == "takeoff" and not source.startswith(("failsafe:", "estop")) and wps[-1, 2] > top:
            # a take-off leaves the floor (below the fence) by design; the height it climbs to must be inside
            reason = f"{wps[-1, 2]:.2f} m is above the geofence ceiling ({top:g} m)"
            self.fire(i, "geofence", f"takeoff to {np.round(wps[-1], 2).tolist()} refused: {reason}", "warning")
            return reason
        if purpose in EXEMPT or source == self.source:
            return None
        at = np.empty(3)
        if not self._exit(wps, at):
            return None
        reason = (f"it leaves the geofence at {np.round(at, 2).tolist()} (walls and ceiling "
                  f"{self.cfg.margin:g} m in, obstacles {self.cfg.margin:g} m out)")
        self.fire(i, "geofence", f"{purpose} to {np.round(wps[-1], 2).tolist()} refused: {reason}", "warning")
        return reason

    def _exit(self, wps: np.ndarray, at: np.ndarray) -> bool:
        """`path_exit_kernel` on this fence: True and the point in `at` where the path leaves it."""
        c = self.cfg
        box_lo, box_hi = self._boxes(self.fleet.cfg.arena)
        return bool(path_exit_kernel(wps, float(c.sample_step), float(c.margin), float(self.size[0] - c.margin),
                                     float(self.size[1] - c.margin), float(self.ceiling - c.margin), box_lo, box_hi, at))

    def outside(self, points: np.ndarray) -> np.ndarray:
        return outside_fence(points, self.size, self.ceiling, self.cfg.margin, self.fleet.cfg.arena)

    def step(self, fleet: Fleet) -> None:
        est, t = fleet.estimate, fleet.clock.now()
        if est is None:
            return
        c, cmd = self.cfg, fleet.command
        box_lo, box_hi = self._boxes(fleet.cfg.arena)
        breaches, active = geofence_kernel(
            fleet.states.codes, self._steady, est.valid, est.position, est.velocity, fleet.targets, cmd is not None,
            est.yaw if cmd is None else cmd.cross_track_error, c.path_tolerance, self.phase, c.margin,
            self.size[0] - c.margin, self.size[1] - c.margin, self.ceiling - c.margin, box_lo, box_hi, c.latency,
            2.0 * c.brake_decel, self._breach, self._stop_at)
        if breaches:
            stop = self._stop_at
            for i in map(int, self._breach.nonzero()[0]):
                self._stop(fleet, i, t, f"heading out of the fence (stopping point {np.round(stop[i], 2).tolist()}): holding")
            active = np.count_nonzero(self.phase != NONE)
        if active:
            for i in map(int, (self.phase != NONE).nonzero()[0]):
                self._advance(fleet, i, t)

    def _boxes(self, arena) -> tuple[np.ndarray, np.ndarray]:
        """The arena's obstacles grown by the margin, (k, dim) minima and maxima (cached)."""
        if not self._fence or self._fence[0] is not arena or self._fence[1] != arena.obstacles:
            m, d = self.cfg.margin, arena.dim
            lo = np.array([np.asarray(b.min, dtype=float) - m for b in arena.obstacles]).reshape(-1, d)
            hi = np.array([np.asarray(b.max, dtype=float) + m for b in arena.obstacles]).reshape(-1, d)
            self._fence = (arena, copy.deepcopy(arena.obstacles), lo, hi)
        return self._fence[2], self._fence[3]

    def _stop(self, fleet: Fleet, i: int, t: float, text: str) -> None:
        if not self.hooks.claim(i, self.kind):
            return
        self.hover(fleet, i)
        self.phase[i] = HOLD
        self.t0[i] = t
        self.hooks.mark_unavailable(i, self.kind)
        self.fire(i, "geofence", text, "warning")

    def _done(self, i: int, text: str | None) -> None:
        self.phase[i] = NONE
        self.hooks.release(i, self.kind)
        self.hooks.mark_available(i, self.kind)
        if text:
            self.fire(i, "geofence_clear", text, "info")

    def _advance(self, fleet: Fleet, i: int, t: float) -> None:
        s = fleet.states[i]
        if s not in AIRBORNE or not self.hooks.owns(i, self.kind):
            self.phase[i] = NONE
            self.hooks.release(i, self.kind)
            if s not in AIRBORNE:
                self.hooks.mark_available(i, self.kind)
            return
        if s == State.LANDING:  # someone landed it: fine, the fence does not hold landings
            self._done(i, None)
            return
        p = fleet.position(i)
        if self.phase[i] == HOLD:
            if s == State.FLYING:  # re-commanded while held: refuse, keep holding
                self.hover(fleet, i)
            if t - self.t0[i] < self.cfg.hold_time:
                return
            if not self.outside(p)[0]:
                self._done(i, "inside the fence: released")
                return
            try:
                self.goal[i] = nearest_inside(p, self.size, self.ceiling, self.cfg.margin, fleet.cfg.arena)
                self._return(fleet, i, p)
            except (UserError, TransitionError, ValueError) as exc:
                self.land(fleet, i)
                self.fire(i, "geofence_land", f"cannot return inside ({exc}): landing")
                self._done(i, None)
                return
            self.phase[i] = RETURN
            self.fire(i, "geofence_return", f"outside the fence at {np.round(p, 2).tolist()}: "
                      f"returning to {np.round(self.goal[i], 2).tolist()}", "warning")
        elif self.phase[i] == RETURN:
            if (s == State.HOVERING and np.linalg.norm(p - self.goal[i]) < ARRIVED) or self._well_inside(p):
                self._done(i, "back inside the fence: released")
            elif not np.allclose(fleet.targets[i], self.goal[i], atol=1e-6):
                self._return(fleet, i, p)

    def _well_inside(self, p: np.ndarray) -> bool:
        """Inside the fence by half the return's extra margin: the way back has done its job
        even if the drone cannot reach the return point itself (another drone hovers there)."""
        return not outside_fence(p, self.size, self.ceiling, self.cfg.margin + RETURN_INSIDE, self.fleet.cfg.arena)[0]

    def _return(self, fleet: Fleet, i: int, p: np.ndarray) -> None:
        """Straight back to the nearest inside point: the reverse of the way out (a planner
        would refuse to start outside the arena)."""
        fleet.fly_path(i, np.stack((p, self.goal[i])), task="failsafe:geofence", source=self.source)
