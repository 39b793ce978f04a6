"""Compiled geometry kernels: segment/box tests, collinear compression, line-of-sight
smoothing (Appendix C-C), cell chains to metres, and point classification for the grid.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def turning_points(points):
    """Indices of the points where a grid polyline changes direction (ends included)."""
    n = points.shape[0]
    keep = np.zeros(n, np.bool_)
    keep[0] = True
    keep[n - 1] = True
    for i in range(1, n - 1):
        for d in range(points.shape[1]):
            a = points[i, d] - points[i - 1, d]
            b = points[i + 1, d] - points[i, d]
            if abs(a - b) > 1e-9:
                keep[i] = True
                break
    return np.nonzero(keep)[0]


@njit(cache=True, nogil=True)
def segment_clear(a, b, lo, hi):
    """True when segment a-b does not enter the open interior of any box [lo_k, hi_k]."""
    dim = a.shape[0]
    for k in range(lo.shape[0]):
        t0 = 0.0
        t1 = 1.0
        hit = True
        for d in range(dim):
            da = b[d] - a[d]
            if abs(da) < 1e-15:
                if a[d] <= lo[k, d] or a[d] >= hi[k, d]:
                    hit = False
                    break
            else:
                u = (lo[k, d] - a[d]) / da
                v = (hi[k, d] - a[d]) / da
                if u > v:
                    u, v = v, u
                if u > t0:
                    t0 = u
                if v < t1:
                    t1 = v
                if t1 - t0 <= 1e-12:
                    hit = False
                    break
        if hit:
            return False
    return True


@njit(cache=True, nogil=True)
def los_smooth(points, lo, hi):
    """Line-of-sight shortcut (Appendix C-C): from each kept point jump to the furthest
    later point in sight. Returns indices into `points` (first and last included)."""
    n = points.shape[0]
    out = np.empty(n, np.int64)
    m = 0
    i = 0
    out[m] = 0
    m += 1
    while i < n - 1:
        j = n - 1
        while j > i + 1 and not segment_clear(points[i], points[j], lo, hi):
            j -= 1
        out[m] = j
        m += 1
        i = j
    return out[:m]


@njit(cache=True, nogil=True)
def polyline_of_cells(cells, strides, res, start, goal, lo, hi, smooth):
    """Metres polyline start -> cell centres -> goal, duplicates dropped, turning points
    only, then (if `smooth`) line-of-sight shortcuts against boxes [lo, hi]."""
    dim = strides.shape[0]
    k = cells.shape[0]
    pts = np.empty((k + 2, dim), np.float64)
    pts[0] = start
    for i in range(k):
        rem = cells[i]
        for d in range(dim):
            c = rem // strides[d]
            rem -= c * strides[d]
            pts[i + 1, d] = (c - 1 + 0.5) * res
    pts[k + 1] = goal
    keep = np.ones(k + 2, np.bool_)
    for i in range(1, k + 2):
        dd = 0.0
        for d in range(dim):
            dd += (pts[i, d] - pts[i - 1, d]) ** 2
        keep[i] = dd > 1e-18
    keep[k + 1] = True          # the exact goal always ends the path
    if k >= 1:
        dd = 0.0
        for d in range(dim):
            dd += (pts[k + 1, d] - pts[k, d]) ** 2
        if dd <= 1e-18:
            keep[k] = False
    pts = pts[keep]
    if pts.shape[0] > 2:
        pts = pts[turning_points(pts)]
    if smooth and pts.shape[0] > 2:
        pts = pts[los_smooth(pts, lo, hi)]
    return pts


@njit(cache=True, nogil=True)
def classify(q, size, res, shape, free, strides, wall_lo, wall_hi, box_lo, box_hi, raw_lo, raw_hi):
    """Per point: code 0 usable (flat cell given), 1 not finite, 2 outside the arena,
    3 inside a raw obstacle, 4 blocked (in an inflated obstacle, too near a wall, or its
    cell is not free); and the flat padded cell (-1 unless code 0 or 4)."""
    n, dim = q.shape
    code = np.zeros(n, np.int64)
    flat = np.full(n, -1, np.int64)
    for i in range(n):
        bad = False
        for d in range(dim):
            if not np.isfinite(q[i, d]):
                bad = True
        if bad:
            code[i] = 1
            continue
        for d in range(dim):
            if q[i, d] < 0.0 or q[i, d] > size[d]:
                bad = True
        if bad:
            code[i] = 2
            continue
        for k in range(raw_lo.shape[0]):
            hit = True
            for d in range(dim):
                if q[i, d] < raw_lo[k, d] or q[i, d] > raw_hi[k, d]:
                    hit = False
                    break
            if hit:
                bad = True
                break
        f = 0
        for d in range(dim):
            c = int(np.floor(q[i, d] / res))
            c = min(max(c, 0), shape[d] - 1)
            f += (c + 1) * strides[d]
        flat[i] = f
        if bad:
            code[i] = 3
            continue
        blocked = not free[f]
        for d in range(dim):
            if q[i, d] < wall_lo[d] - 1e-9 or q[i, d] > wall_hi[d] + 1e-9:
                blocked = True
        if not blocked:
            for k in range(box_lo.shape[0]):
                hit = True
                for d in range(dim):
                    if not (q[i, d] > box_lo[k, d] and q[i, d] < box_hi[k, d]):
                        hit = False
                        break
                if hit:
                    blocked = True
                    break
        if blocked:
            code[i] = 4
    return code, flat
