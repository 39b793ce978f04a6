"""Collision avoidance (report IV-D, Algorithm 1, Fig. 10), in 3-D, vectorised over drones.

For every pair closer than r, the part of a drone's desired velocity pointing towards the
other (v_norm = p^ . v > 0) is removed, keeping the tangential part. The report's weakness
(section VIII): two drones exactly head-on have no tangential part, so both stop for
good. Fix: a deterministic tangential bias. The removed approach speed v_norm is given back,
times `bias`, along side(p^) = unit(p^ x e_z) -- the right-hand side of a drone heading
towards the other ("keep right", as on a road); both drones of a head-on pair therefore
sidestep to opposite sides and pass. For a vertical p^ the side is unit(p^ x e_x). The
bias is perpendicular to p^, so it never adds approach speed to that pair. While closing on
a neighbour a drone also keeps no tangential speed to the left (-side): the path follower's
cross-track pull back to the path (and its integral) would otherwise cancel the sidestep,
and two drones on crossing paths could stand face to face for good (seen in the demo
mission: two drones 0.45 m apart, each pulled back onto its path).
Algorithm 1 processes a drone's neighbours once in turn, so a later projection can bring
back a component towards an earlier neighbour; `passes` > 1 repeats the sweep (Gauss-Seidel)
so the result respects every neighbour in practice. passes = 1, bias = 0 is Algorithm 1.

Two more changes for real (lagging) dynamics, both off in `avoid`'s defaults: the
controller evaluates the rule on positions predicted `avoidance_predict` s ahead with the
estimated velocity (so it reacts before the attitude and velocity loops' lag eats the
margin), and `repulsion` makes drones closer than `avoidance_safe_distance` move apart
instead of only not closer (outside that distance Algorithm 1 lets drones hover side by side).
A third, for estimates that coast: a drone whose last mocap pose is `age` s old may be
`avoidance_uncertainty_rate * age` (capped) from where the estimate puts it, so r and r_safe
of its pairs grow by that much (`grow`).
And one for neighbours that do not avoid (not flown, or flying on without a link: the firmware
keeps the last setpoint for 0.5 s). Algorithm 1 relies on both drones of a pair removing their
own approach speed; against a neighbour that does not, the rule is applied to the velocity
relative to the neighbour's (so a drone backs off at least as fast as the other closes), and the
pair is judged at its closest approach within the prediction horizon, not at its end (two fast
drones crossing have "passed" each other 0.3 s ahead while their true distance still closes).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from groundstation.control.attitude import rot2

_EZ = np.array([0.0, 0.0, 1.0])
_EX = np.array([1.0, 0.0, 0.0])


def side_direction(phat: np.ndarray) -> np.ndarray:
    """Unit vector to the right of direction phat (..., 3): unit(phat x e_z), or phat x e_x if vertical."""
    s = np.cross(phat, _EZ)
    norm = np.linalg.norm(s, axis=-1, keepdims=True)
    alt = np.cross(phat, _EX)
    s = np.where(norm > 0.1, s, alt)
    return s / np.maximum(np.linalg.norm(s, axis=-1, keepdims=True), 1e-12)


@njit(cache=True)
def avoid_kernel(p, vel, predict, v, act, obst, grow, r, bias, passes, repulsion, r_safe, modified):  # pragma: no cover
    """The pair rule of `avoid` in place on v (n, 3); `modified` (n,) set where it acted."""
    n = p.shape[0]
    # Which pairs are within reach, and their directions p^, depends on positions and estimated
    # velocities only, not on the commands v the passes change: found once, and the passes
    # visit only those (for drone a: its neighbours start[a]..start[a + 1] - 1, in index order).
    near = np.empty(n * n, dtype=np.int64)
    geo = np.empty((n * n, 5))  # p^ (3), distance, grow of the pair
    start = np.zeros(n + 1, dtype=np.int64)
    span = abs(predict)  # |closest approach time| <= span
    m = 0
    for a in range(n):
        start[a] = m
        if not act[a]:
            continue
        for b in range(n):
            if b == a or not obst[b]:
                continue
            g = grow[a] + grow[b]  # position uncertainty of the pair
            rab = r + g
            dx, dy, dz = p[b, 0] - p[a, 0], p[b, 1] - p[a, 1], p[b, 2] - p[a, 2]
            ux, uy, uz = vel[b, 0] - vel[a, 0], vel[b, 1] - vel[a, 1], vel[b, 2] - vel[a, 2]
            far = rab + 1e-9 * (1.0 + rab)  # an axis this far apart all over the horizon: out of reach
            if abs(dx) - span * abs(ux) > far or abs(dy) - span * abs(uy) > far:
                continue
            u2 = ux * ux + uy * uy + uz * uz  # judge the pair at its closest approach within the horizon
            tc = min(max(-(dx * ux + dy * uy + dz * uz) / u2, 0.0), predict) if u2 > 1e-12 else predict
            dx, dy, dz = dx + tc * ux, dy + tc * uy, dz + tc * uz
            d2 = dx * dx + dy * dy + dz * dz
            if not (d2 < rab * rab) or d2 < 1e-18:
                continue
            d = np.sqrt(d2)
            near[m] = b
            geo[m, 0], geo[m, 1], geo[m, 2], geo[m, 3], geo[m, 4] = dx / d, dy / d, dz / d, d, g
            m += 1
    start[n] = m
    for _ in range(passes):
        for a in range(n):
            for j in range(start[a], start[a + 1]):  # neighbours in index order, as Algorithm 1's inner loop
                b = near[j]
                px, py, pz, d, g = geo[j, 0], geo[j, 1], geo[j, 2], geo[j, 3], geo[j, 4]
                wx = wy = wz = 0.0  # the neighbour's own velocity, when it does not avoid (not flown, no link)
                if not act[b]:
                    wx, wy, wz = vel[b, 0], vel[b, 1], vel[b, 2]
                # allowed speed towards b: 0 (Algorithm 1), or moving apart inside r_safe
                safe = r_safe + g if r_safe > 0.0 else 0.0
                vn = (px * (v[a, 0] - wx) + py * (v[a, 1] - wy) + pz * (v[a, 2] - wz)
                      + repulsion * max(safe - d, 0.0))
                if vn <= 1e-12:
                    continue
                v[a, 0] -= vn * px
                v[a, 1] -= vn * py
                v[a, 2] -= vn * pz
                if bias > 0.0:
                    sx, sy, sz = py, -px, 0.0  # p^ x e_z
                    ns = np.sqrt(sx * sx + sy * sy)
                    if ns <= 0.1:
                        sx, sy, sz = 0.0, pz, -py  # p^ x e_x
                        ns = np.sqrt(sy * sy + sz * sz)
                    sx, sy, sz = sx / max(ns, 1e-12), sy / max(ns, 1e-12), sz / max(ns, 1e-12)
                    left = sx * v[a, 0] + sy * v[a, 1] + sz * v[a, 2]
                    if left < 0.0:  # never steer to the left of a drone one closes on: keep right
                        v[a, 0] -= left * sx
                        v[a, 1] -= left * sy
                        v[a, 2] -= left * sz
                    k = bias * vn
                    v[a, 0] += k * sx
                    v[a, 1] += k * sy
                    v[a, 2] += k * sz
                modified[a] = True


def avoid(p: np.ndarray, v: np.ndarray, r: float, active: np.ndarray | None = None, bias: float = 0.0,
          passes: int = 1, repulsion: float = 0.0, r_safe: float = 0.0,
          obstacles: np.ndarray | None = None, grow: np.ndarray | None = None,
          velocity: np.ndarray | None = None, predict: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Algorithm 1 on world-frame velocities: p, v (n, 3) -> new v (n, 3), modified (n,) bool.

    Drones with `active` True avoid; drones with `obstacles` True (default: the active ones)
    are avoided, so a drone not under control that is still somewhere (on the floor, or
    lost and drifting) can be an obstacle without being steered. Neighbours of a
    drone are handled in index order, as in the algorithm's inner loop. `repulsion` (1/s)
    > 0 tightens the rule inside `r_safe` (< r): the speed towards a neighbour at distance d
    may be at most -repulsion * (r_safe - d), i.e. drones that got too close move apart.
    `grow` (n,) m widens r and r_safe of every pair by grow[a] + grow[b]: the position
    uncertainty of drones whose estimate coasts without mocap (default: none).
    `velocity` (n, 3) m/s is every drone's estimated velocity (default: at rest) and `predict`
    (s) the horizon: pairs of avoiders are judged at p + predict * velocity; a pair with an
    obstacle that does not avoid at its closest approach within [0, predict], with the rule on
    the velocity relative to the obstacle's.
    Compiled (numba): the pair loop is O(n^2) scalar work, microseconds for 50 drones.
    """
    p = np.ascontiguousarray(p, dtype=np.float64)
    out = np.array(v, dtype=np.float64, copy=True, order="C")
    n = len(p)
    act = np.ones(n, dtype=np.bool_) if active is None else np.ascontiguousarray(active, dtype=np.bool_)
    finite = np.all(np.isfinite(p), axis=1)
    act = act & finite
    obst = act if obstacles is None else np.ascontiguousarray(obstacles, dtype=np.bool_) & finite
    g = np.zeros(n) if grow is None else np.ascontiguousarray(grow, dtype=np.float64)
    vel = np.zeros((n, 3)) if velocity is None else np.ascontiguousarray(velocity, dtype=np.float64)
    modified = np.zeros(n, dtype=np.bool_)
    if n >= 2:
        avoid_kernel(p, vel, float(predict), out, act, obst, g, float(r), float(bias), int(passes), float(repulsion),
                     float(r_safe), modified)
    return out, modified


def algorithm1(v_des_body: np.ndarray, p: np.ndarray, yaw: np.ndarray, r: float) -> np.ndarray:
    """Algorithm 1 exactly as printed, in 2-D: body-frame desired velocities in, body-frame out.

    Reference implementation (a plain loop) for tests. The frame changes use eq. (14)'s
    counter-clockwise rotation with body -> inertial = Rot(yaw) (the printed Rot(-psi) is
    the same map written with a clockwise Rot).
    """
    v_in = rot2(np.asarray(v_des_body, float), np.asarray(yaw, float))
    p = np.asarray(p, float)
    out = v_in.copy()
    N = len(p)
    for n in range(N):
        for i in range(N):
            if i == n:
                continue
            dp = p[i] - p[n]
            dist = np.linalg.norm(dp)
            if dist < r:
                ph = dp / dist
                pt = np.array([-ph[1], ph[0]])  # Rot(pi/2) p^
                v_norm = ph @ out[n]
                v_tan = pt @ out[n]
                if v_norm > 0:
                    out[n] = v_tan * pt
    return rot2(out, -np.asarray(yaw, float))
