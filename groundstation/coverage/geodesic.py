"""Geodesic (shortest free-space path) distances around box obstacles (FORMAT.md; eq. 17-20).

Shortest paths among axis-aligned boxes are straight where the segment is free and
otherwise polylines that bend only on the obstacles' boundary: at box corners in 2-D
(exact visibility graph), on box edges in 3-D. In 3-D the edges are sampled every
`node_spacing` metres (default: twice the grid resolution) plus the corners; the graph of
these samples picks the sequence of edges a path wraps, then every bend slides along its
edge to the exact optimum (coordinate descent with the unfolding formula; corners may
slide along any of their three edges). This is exact for paths over one or several edges
once the sampled graph picks the right edge sequence; near a tie between two sequences
the error is the sampling error (delta^2/2 (1/L1 + 1/L2), delta <= h/2).
1-D obstacles cut the segment: no path (inf).

`Geometry` holds the boxes (grown by a tiny `eps` so boxes that touch block jointly and
grazing a face is allowed), the bend nodes (pushed 2*eps outwards) and the all-pairs
node-to-node geodesics. `Geometry.visibility(points)` precomputes, once per point set,
the straight distance from every point to every node it sees (inf otherwise).
`Geometry.distances(points, vis, P)` then gives d(q_j, p_i) for all cells and UAVs and
the unit vector of the geodesic's last leg at p_i, i.e. grad_p d(q, p) (eq. 20 with
eta = identity). The numba kernels are in kernels.py.
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np
from scipy.sparse.csgraph import shortest_path

from groundstation.core.arena import Arena
from groundstation.coverage.kernels import distances_kernel, visibility_kernel


def _box_nodes(lo: np.ndarray, hi: np.ndarray, push: float, spacing: float) -> np.ndarray:
    """Bend candidates of one box, rows (x (dim), slide lo (dim), slide hi (dim)): corners
    (fixed in 2-D; in 3-D free to slide along their 3 edges) and edge samples (3-D, free
    to slide along their edge), pushed outwards."""
    dim = len(lo)
    if dim == 1:
        return np.empty((0, 3))
    out = []
    for corner in product(*[(0, 1)] * dim):
        x = [hi[a] + push if c else lo[a] - push for a, c in enumerate(corner)]
        out.append(x + (list(lo) + list(hi) if dim == 3 else x + x))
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
                    slo, shi = list(pt), list(pt)
                    slo[ax], shi[ax] = lo[ax], hi[ax]
                    out.append(pt + slo + shi)
    return np.asarray(out, dtype=float)


@dataclass(frozen=True, eq=False)
class Geometry:
    """Boxes, bend nodes and node-to-node geodesics of an arena (see module doc)."""

    lo: np.ndarray          # (B, dim) grown boxes
    hi: np.ndarray
    nodes: np.ndarray       # (P, dim)
    graph: np.ndarray       # (P, P) node-to-node geodesic lengths
    size: np.ndarray        # (dim,)
    pred: np.ndarray        # (P, P) predecessors on the node graph's shortest paths
    elo: np.ndarray         # (P, dim) per axis the range a node may slide along (lo == hi: fixed)
    ehi: np.ndarray

    @classmethod
    def from_arena(cls, arena: Arena, node_spacing: float | None = None) -> "Geometry":
        dim = arena.dim
        size = np.asarray(arena.size, dtype=float)
        eps = 1e-9 * float(size.max())
        spacing = node_spacing or 2 * arena.resolution
        lo = np.array([b.min for b in arena.obstacles], dtype=float).reshape(-1, dim) - eps
        hi = np.array([b.max for b in arena.obstacles], dtype=float).reshape(-1, dim) + eps
        parts = [_box_nodes(np.asarray(b.min, float), np.asarray(b.max, float), 2 * eps, spacing)
                 for b in arena.obstacles]
        rows = np.concatenate(parts) if parts else np.empty((0, 3 * dim))
        nodes = rows[:, :dim]
        keep = np.all((nodes >= 0) & (nodes <= size), axis=1)
        for a, b in zip(lo, hi):
            keep &= ~np.all((nodes > a) & (nodes < b), axis=1)
        rows = rows[keep]
        nodes = np.ascontiguousarray(rows[:, :dim])
        if len(nodes):
            vis = visibility_kernel(nodes, nodes, lo, hi)
            graph, pred = shortest_path(np.where(np.isfinite(vis), vis, 0.0), method="D",
                                        directed=False, return_predecessors=True)
        else:
            graph, pred = np.empty((0, 0)), np.empty((0, 0), dtype=np.int64)
        return cls(lo, hi, nodes, graph, size, pred.astype(np.int64),
                   np.ascontiguousarray(rows[:, dim:2 * dim]), np.ascontiguousarray(rows[:, 2 * dim:]))

    def visibility(self, points: np.ndarray) -> np.ndarray:
        """(N, P) straight distance from each point to each node it sees, inf otherwise."""
        pts = np.ascontiguousarray(points, dtype=float)
        if not len(self.nodes):
            return np.empty((len(pts), 0))
        return visibility_kernel(pts, self.nodes, self.lo, self.hi)

    def node_fields(self, uav: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per UAV: geodesic node -> UAV (n, P) and the last node before the UAV (n, P)."""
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
        return dp, np.ascontiguousarray(last, dtype=np.int64)

    def kernel_args(self, uav: np.ndarray) -> tuple:
        """Arguments after (points, vis, uav) shared by the numba kernels."""
        dp, last = self.node_fields(uav)
        return dp, last, self.nodes, self.lo, self.hi, self.pred, self.elo, self.ehi

    def distances(self, points: np.ndarray, vis: np.ndarray, uav: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Geodesic d (N, n) from every point to every UAV, and grad_p d as (N, n, dim)."""
        uav = np.ascontiguousarray(uav, dtype=float)
        dp, last = self.node_fields(uav)
        return distances_kernel(np.ascontiguousarray(points, dtype=float), vis, uav, dp,
                          last.astype(np.int64), self.nodes, self.lo, self.hi, self.pred,
                          self.elo, self.ehi)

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
