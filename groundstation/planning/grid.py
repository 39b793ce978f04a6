"""The planning grid: the arena's cells with obstacles inflated by the drone's size (IV-B).

A cell is blocked when its centre lies in an obstacle box grown by `inflation`
(= drone radius + margin, at least half a cell) or closer than `wall_clearance` to the
arena's walls. The grid is stored padded by one blocked cell per side and flattened, as
the kernels in `_search.py` expect. With boxes grown by at least half a cell and no
corner cutting, every straight move between free cell centres stays outside the grown
boxes, so paths keep `inflation` clearance (Chebyshev) from every obstacle.

2-D arenas are flown at `altitude`: points may be given with 2 or 3 coordinates, and
waypoints always come out with 3 (z interpolated from start to goal height).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from groundstation.core.arena import Arena
from groundstation.core.errors import UserError
from groundstation.planning import _search, geometry


class PlanningError(UserError):
    """A path cannot be planned: bad start/goal or no connection. One-line message."""


@dataclass(frozen=True)
class PlannerConfig:
    """Planner settings. Lengths in metres."""

    drone_radius: float = 0.07      # Crazyflie 2.x with propellers: ~0.13 m across
    margin: float = 0.18            # extra clearance from obstacles (outside the 0.2 m geofence)
    wall_clearance: float = 0.25    # keep the drone's centre this far from the walls (geofence: 0.2 m)
    altitude: float = 1.0           # flight height in 2-D arenas
    smooth: bool = True             # line-of-sight smoothing (Appendix C-C)

    def validate(self) -> None:
        for name, hi in (("drone_radius", 0.5), ("margin", 2.0), ("wall_clearance", 2.0)):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0 <= v <= hi):
                raise ValueError(f"{name}: must be within 0..{hi:g} m, got {v:g}")
        if not (np.isfinite(self.altitude) and 0 < self.altitude <= 10):
            raise ValueError(f"altitude: must be within (0, 10] m, got {self.altitude:g}")


def _fmt(p) -> str:
    return "(" + ", ".join(f"{float(v):.3f}" for v in np.ravel(p)) + ")"


class PlanningGrid:
    """Inflated occupancy grid of an arena plus the neighbour tables of the kernels."""

    def __init__(self, arena: Arena, config: PlannerConfig | None = None):
        cfg = config or PlannerConfig()
        cfg.validate()
        if arena.dim not in (2, 3):
            raise PlanningError(f"planning needs a 2-D or 3-D arena, this one is {arena.dim}-D")
        self.arena = arena
        self.config = cfg
        self.dim = arena.dim
        self.res = float(arena.resolution)
        self.inflation = max(cfg.drone_radius + cfg.margin, 0.5 * self.res)
        self.shape = tuple(arena.shape)
        size = np.asarray(arena.size, float)
        lo = np.array([b.min for b in arena.obstacles], float).reshape(-1, self.dim) - self.inflation
        hi = np.array([b.max for b in arena.obstacles], float).reshape(-1, self.dim) + self.inflation
        self.box_lo, self.box_hi = lo, hi
        self.raw_lo = np.array([b.min for b in arena.obstacles], float).reshape(-1, self.dim)
        self.raw_hi = np.array([b.max for b in arena.obstacles], float).reshape(-1, self.dim)
        self._size = size
        self._shape = np.array(self.shape, np.int64)
        self.wall_lo = np.full(self.dim, cfg.wall_clearance)
        self.wall_hi = size - cfg.wall_clearance
        c = arena.centres
        free = arena.inside(c, cfg.wall_clearance) & ~arena.in_obstacle(c, self.inflation)
        self.free = free.reshape(self.shape)
        padded = np.zeros(tuple(n + 2 for n in self.shape), dtype=np.bool_)
        padded[tuple(slice(1, -1) for _ in self.shape)] = self.free
        self.padded_shape = padded.shape
        self.flat_free = np.ascontiguousarray(padded.ravel())
        self.strides = np.array([int(np.prod(padded.shape[a + 1:])) for a in range(self.dim)], np.int64)
        self._build_moves()

    def _build_moves(self) -> None:
        vecs = [v for v in itertools.product((-1, 0, 1), repeat=self.dim) if any(v)]
        offs, costs, reqs = [], [], []
        for v in vecs:
            nz = [a for a in range(self.dim) if v[a]]
            offs.append(int(np.dot(v, self.strides)))
            costs.append(self.res * np.sqrt(len(nz)))
            sub = []
            for r in range(1, len(nz)):
                for keep in itertools.combinations(nz, r):
                    s = [v[a] if a in keep else 0 for a in range(self.dim)]
                    sub.append(int(np.dot(s, self.strides)))
            reqs.append(sub)
        width = max(1, max(len(r) for r in reqs))
        self.offs = np.array(offs, np.int64)
        self.costs = np.array(costs, np.float64)
        self.req_cnt = np.array([len(r) for r in reqs], np.int64)
        self.req_off = np.zeros((len(vecs), width), np.int64)
        for j, req in enumerate(reqs):
            self.req_off[j, :len(req)] = req
        self.moves = _search.move_masks(self.flat_free, self.offs, self.req_off, self.req_cnt)

    # ---- conversions -----------------------------------------------------------------
    def horizontal(self, points) -> np.ndarray:
        """The grid coordinates of points given with `dim` or 3 coordinates, shape (..., dim)."""
        p = np.asarray(points, float)
        if p.shape[-1] not in (self.dim, 3):
            raise PlanningError(f"a point needs {self.dim} or 3 coordinates, got {p.shape[-1]}")
        return p[..., : self.dim]

    def flat_of_index(self, idx) -> np.ndarray:
        """Flat padded index of integer grid indices (..., dim)."""
        return (np.asarray(idx, np.int64) + 1) @ self.strides

    def index_of_flat(self, flat) -> np.ndarray:
        """Integer grid indices (..., dim) of flat padded indices."""
        f = np.asarray(flat, np.int64)
        out = np.empty(f.shape + (self.dim,), np.int64)
        for a in range(self.dim):
            out[..., a] = f // self.strides[a]
            f = f - out[..., a] * self.strides[a]
        return out - 1

    def centres_of_flat(self, flat) -> np.ndarray:
        return (self.index_of_flat(flat) + 0.5) * self.res

    def cell_free(self, points) -> np.ndarray:
        """True where the grid cell containing each point is free."""
        q = self.horizontal(points)
        return self.free[tuple(np.moveaxis(self.arena.cell_of(q), -1, 0))]

    def in_raw_obstacle(self, points) -> np.ndarray:
        """Inside or on the boundary of an (uninflated) obstacle, vectorised over boxes."""
        q = self.horizontal(points)
        if not len(self.raw_lo):
            return np.zeros(q.shape[:-1], bool)
        e = q[..., None, :]
        return np.any(np.all((e >= self.raw_lo) & (e <= self.raw_hi), axis=-1), axis=-1)

    def point_clear(self, points) -> np.ndarray:
        """Inside the arena's flyable box and outside (the open interior of) every inflated obstacle."""
        q = self.horizontal(points)
        inside = np.all((q >= self.wall_lo - 1e-9) & (q <= self.wall_hi + 1e-9), axis=-1)
        if not len(self.box_lo):
            return inside
        e = q[..., None, :]
        hit = np.any(np.all((e > self.box_lo) & (e < self.box_hi), axis=-1), axis=-1)
        return inside & ~hit

    def _classify(self, q: np.ndarray):
        return geometry.classify(np.ascontiguousarray(q, dtype=float), self._size, self.res, self._shape,
                                self.flat_free, self.strides, self.wall_lo, self.wall_hi,
                                self.box_lo, self.box_hi, self.raw_lo, self.raw_hi)

    def locate_many(self, points, snap: float = 0.0) -> np.ndarray:
        """Flat cells (n,) for points (n, dim|3) as `locate` would give, -1 where it would fail."""
        q = np.atleast_2d(self.horizontal(points))
        code, flat = self._classify(q)
        out = np.where(code == 0, flat, -1)
        if snap > 0:
            for i in np.flatnonzero((code == 3) | (code == 4)):
                best = self.nearest_free(q[i], snap)
                out[i] = -1 if best is None else best
        return out

    def locate(self, point, what: str, snap: float = 0.0) -> int:
        """Flat cell to plan from/to for `point`; PlanningError naming `what` if unusable.

        Outside the arena is always an error. A point inside an obstacle, inflated or not
        (or in a blocked cell), is an error unless a free cell centre lies within `snap`
        metres, which is then used (the drone serves the point from as close as is safe).
        """
        p = self.horizontal(point)
        code, flat = self._classify(p.reshape(1, -1))
        c = int(code[0])
        if c == 0:
            return int(flat[0])
        size = np.asarray(self.arena.size, float)
        if c == 1:
            raise PlanningError(f"{what} {_fmt(point)} is not a finite point")
        if c == 2:
            raise PlanningError(f"{what} {_fmt(point)} is outside the arena {_fmt(np.zeros(self.dim))}..{_fmt(size)}")
        if snap > 0:
            best = self.nearest_free(p, snap)
            if best is not None:
                return best
        if c == 3:
            extra = f" and no free cell is within {snap:.2f} m" if snap > 0 else ""
            raise PlanningError(f"{what} {_fmt(point)} is inside an obstacle{extra}")
        raise PlanningError(f"{what} {_fmt(point)} is closer than {self.inflation:.2f} m to an obstacle "
                            f"or {self.config.wall_clearance:.2f} m to a wall (inflated obstacle)")

    def nearest_free(self, p: np.ndarray, radius: float) -> int | None:
        """Flat index of the free cell whose centre is nearest to `p`, within `radius`."""
        r = int(np.ceil(radius / self.res)) + 1
        c = self.arena.cell_of(p)
        axes = [np.arange(max(0, c[a] - r), min(self.shape[a], c[a] + r + 1)) for a in range(self.dim)]
        idx = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
        ok = self.free[tuple(idx.T)]
        if not ok.any():
            return None
        idx = idx[ok]
        d = np.linalg.norm((idx + 0.5) * self.res - p, axis=1)
        k = int(np.argmin(d))
        return int(self.flat_of_index(idx[k])) if d[k] <= radius else None

    @cached_property
    def free_count(self) -> int:
        return int(self.free.sum())
