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
eta = identity). Kernels are numba-compiled, parallel over cells.
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numba as nb
import numpy as np
from scipy.sparse.csgraph import shortest_path

from ..arena import Arena


@nb.njit(cache=True)
def _blocked(A, ia, B, ib, lo, hi):
    """True when segment A[ia]-B[ib] meets the open interior of any box (lo[k], hi[k]).
    Slab test per box; rows by index, not views (views in hot loops cost refcounting)."""
    dim = A.shape[1]
    for k in range(lo.shape[0]):
        t0, t1 = 0.0, 1.0
        hit = True
        for ax in range(dim):
            a = A[ia, ax]
            d = B[ib, ax] - a
            if abs(d) < 1e-15:
                if not (lo[k, ax] < a < hi[k, ax]):
                    hit = False
                    break
            else:
                u0 = (lo[k, ax] - a) / d
                u1 = (hi[k, ax] - a) / d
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


def _visibility_py(points, nodes, lo, hi):
    """(N, P) straight distance point -> node where the segment is free, else inf."""
    n, p = points.shape[0], nodes.shape[0]
    out = np.full((n, p), np.inf)
    for j in nb.prange(n):
        for c in range(p):
            if not _blocked(points, j, nodes, c, lo, hi):
                s = 0.0
                for ax in range(points.shape[1]):
                    s += (points[j, ax] - nodes[c, ax]) ** 2
                out[j, c] = np.sqrt(s)
    return out


@nb.njit(cache=True, inline="always")
def _leg(a, b):
    s = 0.0
    for ax in range(a.shape[0]):
        s += (a[ax] - b[ax]) ** 2
    return np.sqrt(s)


@nb.njit(cache=True, inline="always")
def _dist(A, ia, B, ib):
    s = 0.0
    for ax in range(A.shape[1]):
        s += (A[ia, ax] - B[ib, ax]) ** 2
    return np.sqrt(s)


@nb.njit(cache=True)
def _refine(q, p, seq, cnt, nodes, elo, ehi, pts, sweeps):
    """Slide each bend of the path q, nodes[seq[:cnt]], p along the box edge(s) through it
    (edge samples: their edge; 3-D corners: the best of their three edges) to the exact
    optimum: coordinate descent on a convex sum of legs, unfolding formula per bend."""
    dim = q.shape[0]
    for k in range(cnt):
        for ax in range(dim):
            pts[k, ax] = nodes[seq[k], ax]
    for _ in range(sweeps):
        for k in range(cnt):
            c = seq[k]
            prev = q if k == 0 else pts[k - 1]
            nxt = p if k == cnt - 1 else pts[k + 1]
            best, best_a, best_t = np.inf, -1, 0.0
            for a in range(dim):
                if ehi[c, a] <= elo[c, a]:
                    continue
                r1, r2 = 0.0, 0.0
                for ax in range(dim):
                    if ax != a:
                        r1 += (prev[ax] - nodes[c, ax]) ** 2
                        r2 += (nxt[ax] - nodes[c, ax]) ** 2
                r1, r2 = np.sqrt(r1), np.sqrt(r2)
                t = 0.5 * (prev[a] + nxt[a]) if r1 + r2 <= 0.0 else prev[a] + (nxt[a] - prev[a]) * r1 / (r1 + r2)
                t = min(max(t, elo[c, a]), ehi[c, a])
                val = np.sqrt(r1 * r1 + (t - prev[a]) ** 2) + np.sqrt(r2 * r2 + (t - nxt[a]) ** 2)
                if val < best:
                    best, best_a, best_t = val, a, t
            if best_a >= 0:
                for ax in range(dim):
                    pts[k, ax] = nodes[c, ax]
                pts[k, best_a] = best_t
    total = _leg(q, pts[0])
    for k in range(1, cnt):
        total += _leg(pts[k - 1], pts[k])
    return total + _leg(pts[cnt - 1], p)


@nb.njit(cache=True)
def _bent(points, j, uav, i, vis, dp, last, nodes, pred, elo, ehi, refine, seq, pts, bend):
    """Length of the path q_j -> p_i when the segment is blocked (best first node, node
    path, exact bends); its last bend goes into `bend`. Kernels call this only for blocked
    pairs: helpers that write arrays are slow in numba's hot loops, so the visible case
    stays inline in the callers."""
    dim, p = points.shape[1], nodes.shape[0]
    best, arg = np.inf, -1
    for c in range(p):
        v = vis[j, c] + dp[i, c]
        if v < best:
            best, arg = v, c
    if arg < 0:
        for ax in range(dim):
            bend[ax] = uav[i, ax]
        return best
    cl = last[i, arg]
    if refine:                                   # node path arg -> ... -> cl, then exact bends
        cnt, x = 1, arg
        seq[0] = x
        while x != cl and cnt < p:
            x = pred[cl, x]
            seq[cnt] = x
            cnt += 1
        best = min(best, _refine(points[j], uav[i], seq, cnt, nodes, elo, ehi, pts, 8))
        for ax in range(dim):
            bend[ax] = pts[cnt - 1, ax]
    else:
        for ax in range(dim):
            bend[ax] = nodes[cl, ax]
    return best


@nb.njit(cache=True)
def _can_refine(elo, ehi):
    for c in range(elo.shape[0]):
        for ax in range(elo.shape[1]):
            if ehi[c, ax] > elo[c, ax]:
                return True
    return False


@nb.njit(cache=True)
def _distances(points, vis, uav, dp, last, nodes, lo, hi, pred, elo, ehi):
    """d (N, n) and unit last-leg vectors u (N, n, dim) pointing from the last bend to p_i.
    Serial on purpose: one flat loop beats thread launches on a shared 2-core machine."""
    n, k, dim = points.shape[0], uav.shape[0], points.shape[1]
    p = nodes.shape[0]
    refine = _can_refine(elo, ehi)
    d = np.empty((n, k))
    u = np.zeros((n, k, dim))
    seq = np.empty(p, dtype=np.int64)
    pts = np.empty((p, dim))
    bend = np.empty(dim)
    for j in range(n):
        for i in range(k):
            if not _blocked(points, j, uav, i, lo, hi):
                r = _dist(points, j, uav, i)
                d[j, i] = r
                if r > 0.0:
                    for ax in range(dim):
                        u[j, i, ax] = (uav[i, ax] - points[j, ax]) / r
                continue
            if refine:
                d[j, i] = _bent(points, j, uav, i, vis, dp, last, nodes, pred, elo, ehi, refine, seq, pts, bend)
            else:                                # inline: helper calls are slow in hot loops
                best, arg = np.inf, -1
                for c in range(p):
                    v = vis[j, c] + dp[i, c]
                    if v < best:
                        best, arg = v, c
                d[j, i] = best
                for ax in range(dim):
                    bend[ax] = uav[i, ax] if arg < 0 else nodes[last[i, arg], ax]
            r = 0.0
            for ax in range(dim):
                r += (uav[i, ax] - bend[ax]) ** 2
            r = np.sqrt(r)
            if r > 0.0:
                for ax in range(dim):
                    u[j, i, ax] = (uav[i, ax] - bend[ax]) / r
    return d, u


# Serial and parallel builds of the visibility kernel: with 2 cores shared by other processes
# a parallel launch waits for both threads, which costs more than it saves on small grids.
_visibility_par = nb.njit(cache=True, parallel=True)(_visibility_py)
_visibility_ser = nb.njit(cache=True)(_visibility_py)
PARALLEL_WORK = 400_000          # cell-node-box triples above which visibility goes parallel


def _visibility(points, nodes, lo, hi):
    big = len(points) * len(nodes) * max(len(lo), 1) >= PARALLEL_WORK
    return (_visibility_par if big else _visibility_ser)(points, nodes, lo, hi)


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
            vis = _visibility(nodes, nodes, lo, hi)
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
        return _visibility(pts, self.nodes, self.lo, self.hi)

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
        return _distances(np.ascontiguousarray(points, dtype=float), vis, uav, dp,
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
