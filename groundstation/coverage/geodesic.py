"""Geodesic (shortest free-space path) distances around box obstacles (FORMAT.md; eq. 17-20).

Shortest paths among axis-aligned boxes are straight where the segment is free and
otherwise polylines that bend only on the obstacles' boundary: at box corners in 2-D
(exact visibility graph), on box edges in 3-D. In 3-D the edges are sampled every
`node_spacing` metres (default: the grid resolution) plus the corners; a bend off a
sample by delta <= h/2 lengthens a path by at most delta^2/2 (1/L1 + 1/L2), i.e. a few mm
for h = 0.1 m at a metre's distance. 1-D obstacles cut the segment: no path (inf).

`Geometry` holds the boxes (grown by a tiny `eps` so boxes that touch block jointly and
grazing a face is allowed), the bend nodes (pushed 2*eps outwards) and the all-pairs
node-to-node geodesics. `Geometry.visibility(points)` precomputes, once per point set,
the straight distance from every point to every node it sees (inf otherwise).
`Geometry.distances(points, vis, P)` then gives d(q_j, p_i) for all cells and UAVs and
the unit vector of the geodesic's last leg at p_i, i.e. grad_p d(q, p) (eq. 20 with
eta = identity). Kernels are numba-compiled, parallel over cells.
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numba as nb
import numpy as np
from scipy.sparse.csgraph import shortest_path

from ..arena import Arena


@nb.njit(cache=True, inline="always")
def _blocked(a, b, lo, hi):
    """True when segment a-b meets the open interior of any box (lo[k], hi[k])."""
    dim = a.shape[0]
    for k in range(lo.shape[0]):
        t0, t1 = 0.0, 1.0
        hit = True
        for ax in range(dim):
            d = b[ax] - a[ax]
            if abs(d) < 1e-15:
                if not (lo[k, ax] < a[ax] < hi[k, ax]):
                    hit = False
                    break
            else:
                u0 = (lo[k, ax] - a[ax]) / d
                u1 = (hi[k, ax] - a[ax]) / d
                if u0 > u1:
                    u0, u1 = u1, u0
                if u0 > t0:
                    t0 = u0
                if u1 < t1:
                    t1 = u1
                if t0 >= t1:
                    hit = False
                    break
        if hit:
            return True
    return False


@nb.njit(cache=True, parallel=True)
def _visibility(points, nodes, lo, hi):
    """(N, P) straight distance point -> node where the segment is free, else inf."""
    n, p = points.shape[0], nodes.shape[0]
    out = np.full((n, p), np.inf)
    for j in nb.prange(n):
        for c in range(p):
            if not _blocked(points[j], nodes[c], lo, hi):
                s = 0.0
                for ax in range(points.shape[1]):
                    s += (points[j, ax] - nodes[c, ax]) ** 2
                out[j, c] = np.sqrt(s)
    return out


@nb.njit(cache=True, parallel=True)
def _distances(points, vis, uav, dp, last, nodes, lo, hi):
    """d (N, n) and unit last-leg vectors u (N, n, dim) pointing from the last bend to p_i."""
    n, k, dim = points.shape[0], uav.shape[0], points.shape[1]
    p = nodes.shape[0]
    d = np.empty((n, k))
    u = np.zeros((n, k, dim))
    for j in nb.prange(n):
        q = points[j]
        for i in range(k):
            if not _blocked(q, uav[i], lo, hi):
                s = 0.0
                for ax in range(dim):
                    s += (uav[i, ax] - q[ax]) ** 2
                r = np.sqrt(s)
                d[j, i] = r
                if r > 0.0:
                    for ax in range(dim):
                        u[j, i, ax] = (uav[i, ax] - q[ax]) / r
                continue
            best, arg = np.inf, -1
            for c in range(p):
                v = vis[j, c] + dp[i, c]
                if v < best:
                    best, arg = v, c
            d[j, i] = best
            if arg >= 0:
                a = last[i, arg]
                s = 0.0
                for ax in range(dim):
                    s += (uav[i, ax] - nodes[a, ax]) ** 2
                r = np.sqrt(s)
                if r > 0.0:
                    for ax in range(dim):
                        u[j, i, ax] = (uav[i, ax] - nodes[a, ax]) / r
    return d, u


def _box_nodes(lo: np.ndarray, hi: np.ndarray, push: float, spacing: float) -> np.ndarray:
    """Bend candidates of one box: corners (2-D, 3-D) and sampled edges (3-D), pushed outwards."""
    dim = len(lo)
    if dim == 1:
        return np.empty((0, 1))
    out = []
    for corner in product(*[(0, 1)] * dim):
        out.append([hi[a] + push if c else lo[a] - push for a, c in enumerate(corner)])
    if dim == 3:
        for ax in range(3):
            length = hi[ax] - lo[ax]
            cnt = int(np.ceil(length / spacing)) - 1
            if cnt <= 0:
                continue
            ts = lo[ax] + length * np.arange(1, cnt + 1) / (cnt + 1)
            others = [a for a in range(3) if a != ax]
            for side in product((0, 1), repeat=2):
                for t in ts:
                    pt = [0.0, 0.0, 0.0]
                    pt[ax] = t
                    for a, s in zip(others, side):
                        pt[a] = hi[a] + push if s else lo[a] - push
                    out.append(pt)
    return np.asarray(out, dtype=float)


@dataclass(frozen=True, eq=False)
class Geometry:
    """Boxes, bend nodes and node-to-node geodesics of an arena (see module doc)."""

    lo: np.ndarray          # (B, dim) grown boxes
    hi: np.ndarray
    nodes: np.ndarray       # (P, dim)
    graph: np.ndarray       # (P, P) node-to-node geodesic lengths
    size: np.ndarray        # (dim,)

    @classmethod
    def from_arena(cls, arena: Arena, node_spacing: float | None = None) -> "Geometry":
        dim = arena.dim
        size = np.asarray(arena.size, dtype=float)
        eps = 1e-9 * float(size.max())
        spacing = node_spacing or arena.resolution
        lo = np.array([b.min for b in arena.obstacles], dtype=float).reshape(-1, dim) - eps
        hi = np.array([b.max for b in arena.obstacles], dtype=float).reshape(-1, dim) + eps
        parts = [_box_nodes(np.asarray(b.min, float), np.asarray(b.max, float), 2 * eps, spacing)
                 for b in arena.obstacles]
        nodes = np.concatenate(parts) if parts else np.empty((0, dim))
        if len(nodes):
            keep = np.all((nodes >= 0) & (nodes <= size), axis=1)
            inside = np.zeros(len(nodes), dtype=bool)
            for a, b in zip(lo, hi):
                inside |= np.all((nodes > a) & (nodes < b), axis=1)
            nodes = np.ascontiguousarray(nodes[keep & ~inside])
        vis = _visibility(nodes, nodes, lo, hi) if len(nodes) else np.empty((0, 0))
        graph = shortest_path(np.where(np.isfinite(vis), vis, 0.0), method="D", directed=False) \
            if len(nodes) else vis
        return cls(lo, hi, nodes, graph, size)

    def visibility(self, points: np.ndarray) -> np.ndarray:
        """(N, P) straight distance from each point to each node it sees, inf otherwise."""
        pts = np.ascontiguousarray(points, dtype=float)
        if not len(self.nodes):
            return np.empty((len(pts), 0))
        return _visibility(pts, self.nodes, self.lo, self.hi)

    def distances(self, points: np.ndarray, vis: np.ndarray, uav: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Geodesic d (N, n) from every point to every UAV, and grad_p d as (N, n, dim)."""
        uav = np.ascontiguousarray(uav, dtype=float)
        n, p = len(uav), len(self.nodes)
        if p:
            dp0 = self.visibility(uav)                              # (n, P) UAV -> node
            tot = self.graph[None, :, :] + dp0[:, None, :]          # via last node c''
            last = np.argmin(tot, axis=2)
            dp = np.take_along_axis(tot, last[:, :, None], axis=2)[:, :, 0]
        else:
            dp = np.empty((n, 0))
            last = np.empty((n, 0), dtype=np.int64)
        return _distances(np.ascontiguousarray(points, dtype=float), vis, uav, dp,
                          last.astype(np.int64), self.nodes, self.lo, self.hi)

    def project(self, P: np.ndarray, margin: float) -> np.ndarray:
        """Nearest point of the arena shrunk by `margin` outside every box grown by `margin`."""
        P = np.clip(np.array(P, dtype=float), margin, self.size - margin)
        for _ in range(max(1, 2 * len(self.lo))):
            moved = False
            for a, b in zip(self.lo - margin, self.hi + margin):
                inside = np.all((P > a) & (P < b), axis=1)
                if not inside.any():
                    continue
                moved = True
                Q = P[inside]
                # candidate exits: each face of the box, keep those inside the arena
                down, up = Q - a, b - Q
                cost = np.concatenate([down, up], axis=1)
                target = np.concatenate([np.broadcast_to(a, Q.shape), np.broadcast_to(b, Q.shape)], axis=1)
                dim = Q.shape[1]
                lim_ok = np.concatenate([np.broadcast_to(a >= margin, Q.shape),
                                         np.broadcast_to(b <= self.size - margin, Q.shape)], axis=1)
                cost = np.where(lim_ok, cost, np.inf)
                f = np.argmin(cost, axis=1)
                Q[np.arange(len(Q)), f % dim] = target[np.arange(len(Q)), f]
                P[inside] = Q
            if not moved:
                break
        return P
