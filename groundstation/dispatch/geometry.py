"""Plane geometry for the group system: path crossings and safe separation of points.

`crossings(paths, others)` counts proper crossings between the horizontal projections
of polylines (section IV-B: among equally short combinations prefer paths that do not
cross). `spread(centre, count, distance, grid, towards)` places `count` drones that
should all be at one point (an event needing m UAVs, or coincident optimal coverage
positions, Fig. 3) at pairwise distance >= `distance`: on a circle around the point
("split", rotated to the cheapest free placement) or stacked in height ("stack").
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import linear_sum_assignment

from groundstation.planning import PlanningGrid


@dataclass(frozen=True)
class SeparationConfig:
    """How drones that should share a point are kept apart. Metres."""

    mode: Literal["split", "stack"] = "split"
    distance: float = 0.35      # horizontal spacing ("split"); >= the 0.25 m safety distance
    vertical: float = 0.5       # vertical spacing ("stack"): more, because of downwash
    ceiling: float = 2.0        # highest z allowed when stacking in a 2-D arena
    floor: float = 0.3          # lowest z allowed when stacking in a 2-D arena
    angles: int = 24            # rotations tried for a split

    def validate(self) -> None:
        for name, hi in (("distance", 10.0), ("vertical", 5.0)):
            if not 0 < getattr(self, name) <= hi:
                raise ValueError(f"{name}: must be within (0, {hi:g}] m, got {getattr(self, name):g}")
        if not 0 <= self.floor < self.ceiling <= 10:
            raise ValueError(f"floor: need 0 <= floor < ceiling <= 10 m, got floor {self.floor:g}, ceiling {self.ceiling:g}")
        if not 1 <= self.angles <= 360:
            raise ValueError(f"angles: must be within 1..360, got {self.angles}")


def _orient(a, b, c):
    return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])


def polylines_cross(p: np.ndarray, q: np.ndarray) -> bool:
    """True when the x-y projections of polylines p and q properly cross (not just touch)."""
    if len(p) < 2 or len(q) < 2:
        return False
    a0, a1 = p[:-1, None, :2], p[1:, None, :2]
    b0, b1 = q[None, :-1, :2], q[None, 1:, :2]
    d1, d2 = _orient(a0, a1, b0), _orient(a0, a1, b1)
    d3, d4 = _orient(b0, b1, a0), _orient(b0, b1, a1)
    eps = 1e-12
    return bool(np.any((d1 * d2 < -eps) & (d3 * d4 < -eps)))


def trim_end(p: np.ndarray, r: float) -> np.ndarray:
    """The polyline without its last `r` metres (paths meeting at one event all touch there)."""
    if r <= 0 or len(p) < 2:
        return p
    seg = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1)
    total = seg.sum()
    if total <= r:
        return p[:1]
    keep_len = total - r
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    k = int(np.searchsorted(cum, keep_len, side="right")) - 1
    k = min(k, len(seg) - 1)
    frac = (keep_len - cum[k]) / seg[k] if seg[k] > 0 else 0.0
    end = p[k] + frac * (p[k + 1] - p[k])
    return np.vstack([p[: k + 1], end[None]])


def crossings(paths: Sequence[np.ndarray], others: Sequence[np.ndarray] = (), end_radius: float = 0.0) -> int:
    """Crossing pairs among `paths` (each trimmed by `end_radius` at its end) and between
    `paths` and `others` (paths of other moving UAVs)."""
    cut = [trim_end(np.asarray(p), end_radius) for p in paths]
    n = 0
    for i in range(len(cut)):
        for j in range(i + 1, len(cut)):
            n += polylines_cross(cut[i], cut[j])
        for o in others:
            n += polylines_cross(cut[i], np.asarray(o))
    return n


def to3(grid: PlanningGrid, pts: ArrayLike) -> np.ndarray:
    p = np.atleast_2d(np.asarray(pts, float))
    if p.shape[1] == 3:
        return p.copy()
    return np.column_stack([p, np.full(len(p), grid.config.altitude)])


def bottleneck_assignment(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the assignment of a square matrix T that minimises the largest
    assigned entry, and among those the sum (exact: the smallest threshold that admits a
    perfect matching, found by bisection over T's values, then the cheapest matching
    below it)."""
    T = np.asarray(T, float)
    vals = np.unique(T)
    big = 1.0 + 2.0 * float(np.abs(T).sum()) * max(len(T), 1)
    lo, hi = 0, len(vals) - 1
    while lo < hi:                      # the smallest threshold with a perfect matching below it
        mid = (lo + hi) // 2
        r, c = linear_sum_assignment(T > vals[mid])
        if (T > vals[mid])[r, c].any():
            lo = mid + 1
        else:
            hi = mid
    return linear_sum_assignment(np.where(T > vals[lo], big, T))


def spread(centre, count: int, grid: PlanningGrid, sep: SeparationConfig,
           towards: np.ndarray | None = None, speeds: np.ndarray | None = None,
           lead: np.ndarray | None = None) -> np.ndarray:
    """`count` points (count, 3) around `centre`, pairwise >= the separation distance.

    "split": on a circle of radius d / (2 sin(pi/count)) around the centre, the rotation
    chosen among `sep.angles` so that every point is clear of the inflated obstacles
    (most clear first) and, if `towards` (UAV positions) is given, the straight-line
    assignment from them is shortest. With `speeds` (and `lead`, the time each UAV needs
    to reach its `towards` point; default 0) the rotation whose last UAV arrives first
    wins instead (the bottleneck assignment of the arrival times lead + distance / speed,
    then their sum): an event waits for its last UAV, so a slow UAV's slot should be the
    near one. Falls back to the best partial placement.
    "stack": same x-y, heights spaced by `sep.vertical` around the centre's height,
    shifted to fit between floor and ceiling (2-D) or the arena's height (3-D).
    """
    c = to3(grid, centre)[0]
    if count <= 1:
        return c[None].copy()
    if sep.mode == "stack":
        z = c[2] + (np.arange(count) - (count - 1) / 2) * sep.vertical
        lo, hi = (sep.floor, sep.ceiling) if grid.dim == 2 else (grid.wall_lo[2], grid.wall_hi[2])
        z = z + max(0.0, lo - z.min()) - max(0.0, z.max() - hi)
        return np.column_stack([np.tile(c[:2], (count, 1)), z])
    radius = sep.distance / (2 * np.sin(np.pi / count))
    th = 2 * np.pi * (np.arange(sep.angles)[:, None] / sep.angles / count + np.arange(count)[None, :] / count)
    cand = np.stack([c[0] + radius * np.cos(th), c[1] + radius * np.sin(th), np.full(th.shape, c[2])], axis=-1)
    flat = cand.reshape(-1, 3)
    clear = (grid.point_clear(flat) & grid.cell_free(flat)).reshape(th.shape).sum(axis=1)
    cost = np.zeros(sep.angles)
    last = np.zeros(sep.angles)
    if towards is not None and len(towards):
        t = np.atleast_2d(np.asarray(towards, float))[:, :2]
        d = np.linalg.norm(t[None, :, None, :] - cand[:, None, :, :2], axis=-1)   # (angles, uavs, count)
        if speeds is not None and len(t) == count:
            s = np.asarray(speeds, float).reshape(-1, 1)
            t0 = np.zeros((count, 1)) if lead is None else np.asarray(lead, float).reshape(-1, 1)
            for a in range(sep.angles):
                T = t0 + d[a] / s
                r, col = bottleneck_assignment(T)
                last[a], cost[a] = T[r, col].max(), T[r, col].sum()
        else:
            for a in range(sep.angles):
                r, col = linear_sum_assignment(d[a])
                cost[a] = d[a][r, col].sum()
    best = min(range(sep.angles), key=lambda a: (-int(clear[a]), round(float(last[a]), 9), round(float(cost[a]), 9), a))
    if clear[best] == count:
        return cand[best]
    packed = _pack_near(c, count, grid, sep.distance)
    return packed if packed is not None else cand[best]


def _pack_near(c: np.ndarray, count: int, grid: PlanningGrid, distance: float) -> np.ndarray | None:
    """Greedy fallback when no rotated circle fits (corners, narrow gaps): the free cell
    centres nearest to `c`, each at least `distance` from those already taken."""
    h = grid.horizontal(c)
    for reach in (2.0, 4.0, 8.0):
        r = reach * distance * count
        lo = np.maximum(grid.arena.cell_of(h - r), 0)
        hi = np.minimum(grid.arena.cell_of(h + r) + 1, np.array(grid.shape))
        axes = [np.arange(lo[a], hi[a]) for a in range(grid.dim)]
        idx = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
        idx = idx[grid.free[tuple(idx.T)]]
        pts = (idx + 0.5) * grid.res
        pts = pts[grid.point_clear(pts)]
        pts = pts[np.argsort(np.linalg.norm(pts - h, axis=1), kind="stable")]
        taken: list[np.ndarray] = []
        for p in pts:
            if all(np.linalg.norm(p - q) >= distance for q in taken):
                taken.append(p)
                if len(taken) == count:
                    out = np.array(taken)
                    if grid.dim == 2:
                        out = np.column_stack([out, np.full(count, c[2])])
                    return out
    return None
