"""numba kernels of the coverage package: segment-box tests, geodesic legs, and the fused
pass over the cells that gives J, its gradient and the m-th closest ranks.

All compiled kernels live in this one module on purpose: numba's on-disk cache is keyed
per source file, so a kernel inlined from another module would keep running its stale
compiled copy after that module changed. Geometry and meaning: see geodesic.py and cost.py.
Performance notes (measured, numba 0.68): helper functions that write arrays and are
called per cell-UAV pair cost ~0.1-1 us per call here, so the visible case (most pairs)
is written inline in the hot loops and helpers run only for blocked pairs; rows are
passed as (array, index), never as views.
"""
from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True)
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


@nb.njit(cache=True, inline="always")
def _refine(points, j, uav, i, seq, cnt, nodes, elo, ehi, pts, sweeps):
    """Slide each bend of the path q_j, nodes[seq[:cnt]], p_i along the box edge(s) through
    it (edge samples: their edge; 3-D corners: the best of their three edges) to the exact
    optimum: coordinate descent on a convex sum of legs, unfolding formula per bend.
    pts (>= cnt + 2, dim) receives the whole path: q, the bends, p."""
    dim = points.shape[1]
    for ax in range(dim):
        pts[0, ax] = points[j, ax]
        pts[cnt + 1, ax] = uav[i, ax]
    for k in range(cnt):
        for ax in range(dim):
            pts[k + 1, ax] = nodes[seq[k], ax]
    for _ in range(sweeps):
        moved = 0.0
        for k in range(1, cnt + 1):
            c = seq[k - 1]
            best, best_a, best_t = np.inf, -1, 0.0
            for a in range(dim):
                if ehi[c, a] <= elo[c, a]:
                    continue
                r1, r2 = 0.0, 0.0
                for ax in range(dim):
                    if ax != a:
                        r1 += (pts[k - 1, ax] - nodes[c, ax]) ** 2
                        r2 += (pts[k + 1, ax] - nodes[c, ax]) ** 2
                r1, r2 = np.sqrt(r1), np.sqrt(r2)
                pa, na = pts[k - 1, a], pts[k + 1, a]
                t = 0.5 * (pa + na) if r1 + r2 <= 0.0 else pa + (na - pa) * r1 / (r1 + r2)
                t = min(max(t, elo[c, a]), ehi[c, a])
                val = np.sqrt(r1 * r1 + (t - pa) ** 2) + np.sqrt(r2 * r2 + (t - na) ** 2)
                if val < best:
                    best, best_a, best_t = val, a, t
            if best_a >= 0:
                for ax in range(dim):
                    v = best_t if ax == best_a else nodes[c, ax]
                    moved = max(moved, abs(pts[k, ax] - v))
                    pts[k, ax] = v
        if moved < 1e-10:                        # converged (0.1 nm): one bend settles in one sweep
            break
    total = 0.0
    for k in range(cnt + 1):
        s = 0.0
        for ax in range(dim):
            s += (pts[k + 1, ax] - pts[k, ax]) ** 2
        total += np.sqrt(s)
    return total


@nb.njit(cache=True, inline="always")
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
        best = min(best, _refine(points, j, uav, i, seq, cnt, nodes, elo, ehi, pts, 8))
        for ax in range(dim):
            bend[ax] = pts[cnt, ax]
    else:
        for ax in range(dim):
            bend[ax] = nodes[cl, ax]
    return best


@nb.njit(cache=True, nogil=True)
def _can_refine(elo, ehi):
    for c in range(elo.shape[0]):
        for ax in range(elo.shape[1]):
            if ehi[c, ax] > elo[c, ax]:
                return True
    return False


@nb.njit(cache=True, nogil=True)
def distances_kernel(points, vis, uav, dp, last, nodes, lo, hi, pred, elo, ehi):
    """d (N, n) and unit last-leg vectors u (N, n, dim) pointing from the last bend to p_i.
    Serial on purpose: one flat loop beats thread launches on a shared 2-core machine."""
    n, k, dim = points.shape[0], uav.shape[0], points.shape[1]
    p = nodes.shape[0]
    refine = _can_refine(elo, ehi)
    d = np.empty((n, k))
    u = np.zeros((n, k, dim))
    seq = np.empty(p, dtype=np.int64)
    pts = np.empty((p + 2, dim))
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


def visibility_kernel(points, nodes, lo, hi):
    big = len(points) * len(nodes) * max(len(lo), 1) >= PARALLEL_WORK
    return (_visibility_par if big else _visibility_ser)(points, nodes, lo, hi)


@nb.njit(cache=True, nogil=True)
def fused_kernel(points, vis, uav, speeds, levels, W, M, dp, last, nodes, lo, hi, pred, elo, ehi,
                 power=2, leg_floor=0.0):
    """One serial pass over the cells: the M closest UAVs in travel time, J, grad, mass.

    `power` 2: J = sum W t^2 (FORMAT.md's squared cost, eq. 1 with f(x) = x^2), grad eq. 18d,
    mass = sum W / s^2 (so p - grad / (2 mass) is the Lloyd centroid). `power` 1: J = sum W t
    (the mean, f(x) = x), grad = sum W / s * u (u the unit last leg), mass = sum W / (s *
    max(last leg, leg_floor)) (so p - grad / mass is the Weiszfeld step towards the weighted
    geometric median of the last bends). The squared arithmetic is the same either way.

    Euclidean distance bounds the geodesic from below, so per cell the UAVs are visited
    in order of Euclidean time and the (costlier) geodesic stops once the next bound
    exceeds the current M-th exact time: typically M + 1 geodesics instead of n.
    """
    N, n, dim = points.shape[0], uav.shape[0], points.shape[1]
    p, nbox = nodes.shape[0], lo.shape[0]
    refine = _can_refine(elo, ehi)
    seq = np.empty(p, dtype=np.int64)
    pts = np.empty((p + 2, dim))
    bend = np.empty(dim)
    inv2 = 1.0 / (speeds * speeds)
    inv1 = 1.0 / speeds
    ranks = np.empty((N, M), dtype=np.int64)
    grad = np.zeros((n, dim))
    mass = np.zeros(n)
    bound = np.empty(n)
    border = np.empty(n, dtype=np.int64)
    order = np.empty(M, dtype=np.int64)
    tm = np.empty(M)
    dm = np.empty(M)
    um = np.empty((M, dim))
    lm = np.empty(M)
    cost = 0.0
    for j in range(N):
        for i in range(n):                        # Euclidean time bounds, insertion-sorted
            s = 0.0
            for ax in range(dim):
                s += (points[j, ax] - uav[i, ax]) ** 2
            t = s * inv2[i]
            pos = i
            while pos > 0 and bound[pos - 1] > t:
                bound[pos] = bound[pos - 1]
                border[pos] = border[pos - 1]
                pos -= 1
            bound[pos] = t
            border[pos] = i
        cnt = 0
        for r in range(n):
            if cnt == M and bound[r] >= tm[M - 1]:
                break
            i = border[r]
            if nbox > 0 and _blocked(points, j, uav, i, lo, hi):
                if refine:
                    dd = _bent(points, j, uav, i, vis, dp, last, nodes, pred, elo, ehi, refine, seq, pts, bend)
                else:                            # inline: helper calls are slow in hot loops
                    dd, arg = np.inf, -1
                    for c in range(p):
                        v = vis[j, c] + dp[i, c]
                        if v < dd:
                            dd, arg = v, c
                    for ax in range(dim):
                        bend[ax] = uav[i, ax] if arg < 0 else nodes[last[i, arg], ax]
            else:
                dd = np.sqrt(bound[r] / inv2[i])
                for ax in range(dim):
                    bend[ax] = points[j, ax]
            t = dd * dd * inv2[i]
            if cnt < M:
                pos = cnt
                cnt += 1
            elif t < tm[M - 1]:
                pos = M - 1
            else:
                continue
            # ties: the lower UAV index first, as in tessellation.ranks_from_times
            while pos > 0 and (tm[pos - 1] > t or (tm[pos - 1] == t and order[pos - 1] > i)):
                tm[pos] = tm[pos - 1]
                dm[pos] = dm[pos - 1]
                order[pos] = order[pos - 1]
                lm[pos] = lm[pos - 1]
                for ax in range(dim):
                    um[pos, ax] = um[pos - 1, ax]
                pos -= 1
            tm[pos] = t
            dm[pos] = dd
            order[pos] = i
            lg = 0.0
            for ax in range(dim):
                um[pos, ax] = uav[i, ax] - bend[ax]
                lg += um[pos, ax] ** 2
            lg = np.sqrt(lg)
            lm[pos] = lg
            for ax in range(dim):
                um[pos, ax] = um[pos, ax] / lg if lg > 0.0 else 0.0
        for r in range(M):
            ranks[j, r] = order[r]
        for lv in range(levels.shape[0]):
            w = W[lv, j]
            if w <= 0.0:
                continue
            r = min(levels[lv], n) - 1
            k = order[r]
            if power == 2:
                cost += w * tm[r]
                if tm[r] < np.inf:
                    c = w * 2.0 * dm[r] * inv2[k]
                    for ax in range(dim):
                        grad[k, ax] += c * um[r, ax]
                    mass[k] += w * inv2[k]
            else:
                cost += w * dm[r] * inv1[k]
                if dm[r] < np.inf:
                    c = w * inv1[k]
                    for ax in range(dim):
                        grad[k, ax] += c * um[r, ax]
                    mass[k] += c / max(lm[r], leg_floor)
    return cost, grad, mass, ranks
