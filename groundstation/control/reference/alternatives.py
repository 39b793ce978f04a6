"""The path-following alternatives of the report's Appendix C, as setpoint selectors.

Each picks, per drone, a waypoint index `cur` (monotone along the path) and a position
setpoint that the position loop then flies to; the tangent speed of the profile is not
used (the appendix drives a point mass with position control). Vectorised over drones on
padded paths W (n, K, 3) with `nwp` (n,) real waypoints each.

- radius (C-A): the farthest waypoint, contiguous from `cur`, inside a radius around the UAV.
- error_radius (C-B): the next waypoint once the UAV is within the radius of the current one.
- line_of_sight (C-C): the farthest waypoint, contiguous from `cur`, whose straight line from
  the UAV crosses no obstacle; capped at `reach` m from the UAV so an obstacle-free figure
  eight is not short-cut across.
- curvature_lengthened (C-D): error-radius waypoint, with the vector from the UAV to it
  lengthened by the factor (1 + c), c = k (1 - kappa_n), kappa_n = min(r_sharp / r, 1) the
  curvature at the waypoint mapped to [0, 1] (straight: c = k; sharp turn: c = 0).
"""
from __future__ import annotations

import numpy as np


def _contiguous_last(ok: np.ndarray, cur: np.ndarray, nwp: np.ndarray) -> np.ndarray:
    """Largest j >= cur with ok[cur..j] all True and j < nwp (cur itself if ok[cur] is False)."""
    K = ok.shape[1]
    j = np.arange(K)[None, :]
    stop = (j >= cur[:, None]) & (~ok | (j >= nwp[:, None]))
    first = np.where(stop.any(axis=1), np.argmax(stop, axis=1), K)
    return np.maximum(first - 1, cur)


def radius_select(x: np.ndarray, W: np.ndarray, nwp: np.ndarray, cur: np.ndarray, radius: float) -> np.ndarray:
    """Appendix C-A: new `cur` = farthest contiguous waypoint inside `radius` of x."""
    inside = np.linalg.norm(W - x[:, None, :], axis=-1) < radius
    return _contiguous_last(inside, cur, nwp)


def error_radius_select(x: np.ndarray, W: np.ndarray, nwp: np.ndarray, cur: np.ndarray, radius: float) -> np.ndarray:
    """Appendix C-B: advance `cur` past every waypoint already within `radius` of x (in order)."""
    inside = np.linalg.norm(W - x[:, None, :], axis=-1) < radius
    last = _contiguous_last(inside, cur, nwp)
    reached = inside[np.arange(len(x)), cur]
    return np.where(reached, np.minimum(last + 1, nwp - 1), cur)


def segments_hit_boxes(p0: np.ndarray, p1: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Slab test: does segment p0 (n, 3) -> p1 (n, K, 3) cross any box lo/hi (B, 3)? -> (n, K)."""
    if len(lo) == 0:
        return np.zeros(p1.shape[:2], dtype=bool)
    a = p0[:, None, None, :]  # (n, 1, 1, 3)
    d = p1[:, :, None, :] - a  # (n, K, 1, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo[None, None] - a) / d
        t2 = (hi[None, None] - a) / d
    parallel = np.abs(d) < 1e-12
    inside_slab = (a >= lo[None, None]) & (a <= hi[None, None])
    tmin_ax = np.where(parallel, np.where(inside_slab, -np.inf, np.inf), np.minimum(t1, t2))
    tmax_ax = np.where(parallel, np.where(inside_slab, np.inf, -np.inf), np.maximum(t1, t2))
    tmin = np.max(tmin_ax, axis=-1)
    tmax = np.min(tmax_ax, axis=-1)
    hit = (tmax >= np.maximum(tmin, 0.0)) & (tmin <= 1.0)
    return hit.any(axis=-1)


def line_of_sight_select(x: np.ndarray, W: np.ndarray, nwp: np.ndarray, cur: np.ndarray, reach: float,
                         lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Appendix C-C: farthest contiguous waypoint in sight (no box crossed) and within `reach`."""
    visible = ~segments_hit_boxes(x, W, lo, hi)
    near = np.linalg.norm(W - x[:, None, :], axis=-1) < reach
    return _contiguous_last(visible & near, cur, nwp)


def lengthened_setpoint(x: np.ndarray, target: np.ndarray, radius_at_target: np.ndarray, k: float,
                        r_sharp: float) -> np.ndarray:
    """Appendix C-D: x + (1 + c)(target - x), c = k (1 - min(r_sharp / r, 1))."""
    kappa_n = np.minimum(r_sharp / radius_at_target, 1.0)  # r = inf (straight) -> 0
    c = k * (1.0 - kappa_n)
    return x + (1.0 + c)[:, None] * (target - x)


def box_arrays(obstacles) -> tuple[np.ndarray, np.ndarray]:
    """Arena `Box` list (2-D or 3-D) -> lo, hi (B, 3); 2-D boxes span all heights."""
    lo, hi = [], []
    for b in obstacles or []:
        mn, mx = list(b.min), list(b.max)
        if len(mn) == 2:
            mn, mx = mn + [-np.inf], mx + [np.inf]
        lo.append(mn)
        hi.append(mx)
    return np.asarray(lo, float).reshape(-1, 3), np.asarray(hi, float).reshape(-1, 3)
