"""Curvature velocity profile (report IV-C2, eq. 16 and Appendix D).

The curvature at a waypoint is 1/r of the circumcircle through it and its two neighbours;
the desired speed is v_des(r) = f(r) + v_min with f(r) = max(v_max - v_min - c/r, 0).
(The report's case condition reads `(v_max - v_min) - 1/r > 0`, without the c of the value
it guards; that would make f jump from (v_max - v_min)(1 - c) to 0 at r = 1/(v_max - v_min).
We use the condition with c, which is what "clip at zero so v_min is reached" describes
and makes f continuous.)
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from groundstation.control.config import ProfileConfig


def _det3(m: np.ndarray) -> np.ndarray:
    """Determinant of stacked 3x3 matrices (..., 3, 3)."""
    return (m[..., 0, 0] * (m[..., 1, 1] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 1])
            - m[..., 0, 1] * (m[..., 1, 0] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 0])
            + m[..., 0, 2] * (m[..., 1, 0] * m[..., 2, 1] - m[..., 1, 1] * m[..., 2, 0]))


def circumcircle_2d(p1: np.ndarray, p2: np.ndarray, p3: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre (..., 2) and radius (...) of the circle through three 2-D points: Appendix D.

    D1..D4 are the cofactors of eq. (26)-(27); x0 = -D2/(2 D1), y0 = -D3/(2 D1) (the report
    prints +D3, a sign slip: completing the square in eq. (28) gives the minus) and
    r = sqrt(D2^2 + D3^2 - 4 D1 D4) / (2 |D1|). Collinear points give r = inf.
    """
    pts = np.stack([np.asarray(p, dtype=float) for p in (p1, p2, p3)], axis=-2)  # (..., 3, 2)
    sq = np.sum(pts * pts, axis=-1)
    x, y = pts[..., 0], pts[..., 1]
    one = np.ones_like(x)
    d1 = _det3(np.stack((x, y, one), axis=-1))
    d2 = -_det3(np.stack((sq, y, one), axis=-1))
    d3 = _det3(np.stack((sq, x, one), axis=-1))
    d4 = -_det3(np.stack((sq, x, y), axis=-1))
    with np.errstate(divide="ignore", invalid="ignore"):
        centre = np.stack((-d2 / (2 * d1), -d3 / (2 * d1)), axis=-1)
        r = np.sqrt(np.maximum(d2 * d2 + d3 * d3 - 4 * d1 * d4, 0.0)) / (2 * np.abs(d1))
    degenerate = np.abs(d1) <= 1e-12 * np.maximum(np.max(sq, axis=-1), 1e-300)
    return np.where(degenerate[..., None], np.nan, centre), np.where(degenerate, np.inf, r)


def circumradius(p1: np.ndarray, p2: np.ndarray, p3: np.ndarray) -> np.ndarray:
    """Circumradius of three points in 2-D or 3-D (...): r = |a||b||a-b| / (2 |a x b|).

    Same circle as Appendix D's determinant in the plane of the points; inf when collinear.
    """
    p1, p2, p3 = (np.asarray(p, dtype=float) for p in (p1, p2, p3))
    a, b = p1 - p2, p3 - p2
    if a.shape[-1] == 2:
        cross = np.abs(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])
    else:
        cross = np.linalg.norm(np.cross(a, b), axis=-1)
    la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, a - b))
    scale = np.maximum(la * lb, 1e-300)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = la * lb * lc / (2.0 * cross)
    return np.where(cross <= 1e-12 * scale, np.inf, r)


def waypoint_radii(waypoints: np.ndarray) -> np.ndarray:
    """Circumradius at every waypoint (k,) from its neighbours; the two ends get inf."""
    w = np.asarray(waypoints, dtype=float)
    r = np.full(len(w), np.inf)
    if len(w) >= 3:
        r[1:-1] = circumradius(w[:-2], w[1:-1], w[2:])
    return r


def f_of_r(r: np.ndarray, v_max: float, v_min: float, c: float) -> np.ndarray:
    """f(r) of eq. (16): max(v_max - v_min - c/r, 0); r = inf gives v_max - v_min."""
    inv = 1.0 / np.asarray(r, dtype=float)  # 1/inf = 0
    return np.maximum((v_max - v_min) - c * inv, 0.0)


def desired_speed(r: np.ndarray, profile: ProfileConfig) -> np.ndarray:
    """v_des(r) = f(r) + v_min (eq. 16), m/s."""
    return f_of_r(r, profile.v_max, profile.v_min, profile.c) + profile.v_min


def segment_speeds(waypoints: np.ndarray, profile: ProfileConfig, radii: np.ndarray | None = None) -> np.ndarray:
    """Speed (k-1,) of each segment: the slower of its two end vertices' v_des (`radii`: the
    path's `waypoint_radii`, if the caller has them).

    With `profile.decel` > 0 a backward pass then caps each segment so that decelerating
    at `decel` over its length reaches the next segment's speed (no overshoot into a turn).
    The end vertices take their neighbour's curvature (a path end is not a straight line).
    """
    w = np.asarray(waypoints, dtype=float)
    if len(w) < 2:
        raise ValueError("a path needs at least 2 waypoints")
    r = waypoint_radii(w) if radii is None else np.array(radii, dtype=float)
    if len(w) >= 3:
        r[0], r[-1] = r[1], r[-2]
    vv = desired_speed(r, profile)
    seg = np.minimum(vv[:-1], vv[1:])
    if profile.decel > 0 and len(seg) > 1:
        lengths = np.linalg.norm(np.diff(w, axis=0), axis=1)
        for i in range(len(seg) - 2, -1, -1):  # once per path, not per control tick
            seg[i] = min(seg[i], np.sqrt(seg[i + 1] ** 2 + 2.0 * profile.decel * lengths[i]))
    return seg


def curvature_profile(profile: ProfileConfig | None = None) -> Callable[[np.ndarray], np.ndarray]:
    """The curvature velocity profile of eq. 16 as a planner `speeds_fn`: one desired speed per
    segment, slower where the path bends."""
    cfg = profile or ProfileConfig()
    return lambda waypoints: segment_speeds(waypoints, cfg)
