"""Compiled graph-search kernels on a padded, flattened occupancy grid (section IV-B).

The grid is padded by one blocked cell on every side, so a neighbour's flat index is
`cell + offset` with no bounds checks. A move along a diagonal is allowed only when all
cells of the hypercube it spans are free (no corner cutting), which keeps straight
segments between cell centres clear of the inflated boxes (see grid.py).

Kernels: A* with the exact N-D octile heuristic,
Dijkstra from one source with early stop once given cells are settled, parent-chain
extraction, collinear compression and line-of-sight smoothing against boxes.
"""
from __future__ import annotations

import numpy as np
from numba import njit

INF = np.inf
SQ2 = np.sqrt(2.0)
SQ3 = np.sqrt(3.0)


@njit(cache=True)
def move_masks(free, offs, req_off, req_cnt):
    """Bit j of cell c is set when the move c -> c + offs[j] is allowed (both free, no
    corner cut). Computed once per grid so the searches test one bit per neighbour."""
    n = free.shape[0]
    out = np.zeros(n, np.uint32)
    for c in range(n):
        if not free[c]:
            continue
        m = np.uint32(0)
        for j in range(offs.shape[0]):
            nb = c + offs[j]
            if nb < 0 or nb >= n or not free[nb]:
                continue
            ok = True
            for r in range(req_cnt[j]):
                q = c + req_off[j, r]
                if not free[q]:
                    ok = False
                    break
            if ok:
                m |= np.uint32(1) << np.uint32(j)
        out[c] = m
    return out


@njit(cache=True)
def _heuristic(cell, gc, strides, res):
    """Exact free-space cost on the N-D 3^N-1 connected grid (generalised octile)."""
    dim = strides.shape[0]
    if dim == 2:
        x = cell // strides[0]
        y = cell - x * strides[0]
        a = abs(x - gc[0])
        b = abs(y - gc[1])
        if a > b:
            a, b = b, a
        return res * (SQ2 * a + (b - a))
    x = cell // strides[0]
    r = cell - x * strides[0]
    y = r // strides[1]
    z = r - y * strides[1]
    a = abs(x - gc[0])
    b = abs(y - gc[1])
    c = abs(z - gc[2])
    if a > b:
        a, b = b, a
    if b > c:
        b, c = c, b
    if a > b:
        a, b = b, a
    return res * (SQ3 * a + SQ2 * (b - a) + (c - b))


@njit(cache=True)
def _key(f):
    return np.floor(f * 1e9 + 0.5) * 1e-9


@njit(cache=True)
def astar(moves, offs, costs, strides, start, goal, res):
    """A* from flat `start` to flat `goal`. Returns (cost, parent); cost is inf if unreachable.

    Indexed binary heap with decrease-key (at most one entry per cell, so its arrays never
    grow) on keys (f rounded to 1e-9 m, h): ties in f go to the deeper node. Closed nodes
    are not reopened (the heuristic is consistent).
    """
    n = moves.shape[0]
    dim = strides.shape[0]
    gc = np.empty(dim, np.int64)
    rem = goal
    for d in range(dim):
        gc[d] = rem // strides[d]
        rem -= gc[d] * strides[d]
    g = np.full(n, INF)
    parent = np.full(n, -1, np.int64)
    closed = np.zeros(n, np.bool_)
    pos = np.full(n, -1, np.int64)
    k1 = np.empty(n, np.float64)
    k2 = np.empty(n, np.float64)
    hv = np.empty(n, np.int64)
    g[start] = 0.0
    h0 = _heuristic(start, gc, strides, res)
    k1[0] = _key(h0)
    k2[0] = h0
    hv[0] = start
    pos[start] = 0
    size = 1
    nnb = offs.shape[0]
    while size > 0:
        cell = hv[0]
        pos[cell] = -1
        size -= 1
        if size > 0:
            a1 = k1[size]
            a2 = k2[size]
            av = hv[size]
            i = 0
            while True:
                c = 2 * i + 1
                if c >= size:
                    break
                if c + 1 < size and (k1[c + 1] < k1[c] or (k1[c + 1] == k1[c] and k2[c + 1] < k2[c])):
                    c += 1
                if k1[c] < a1 or (k1[c] == a1 and k2[c] < a2):
                    k1[i] = k1[c]
                    k2[i] = k2[c]
                    hv[i] = hv[c]
                    pos[hv[i]] = i
                    i = c
                else:
                    break
            k1[i] = a1
            k2[i] = a2
            hv[i] = av
            pos[av] = i
        closed[cell] = True
        if cell == goal:
            return g[goal], parent
        gcell = g[cell]
        mv = moves[cell]
        for j in range(nnb):
            if not (mv >> np.uint32(j)) & np.uint32(1):
                continue
            nb = cell + offs[j]
            if closed[nb]:
                continue
            ng = gcell + costs[j]
            if ng < g[nb]:
                g[nb] = ng
                parent[nb] = cell
                h = _heuristic(nb, gc, strides, res)
                f = _key(ng + h)
                i = pos[nb]
                if i < 0:
                    i = size
                    size += 1
                while i > 0:
                    p = (i - 1) >> 1
                    if f < k1[p] or (f == k1[p] and h < k2[p]):
                        k1[i] = k1[p]
                        k2[i] = k2[p]
                        hv[i] = hv[p]
                        pos[hv[i]] = i
                        i = p
                    else:
                        break
                k1[i] = f
                k2[i] = h
                hv[i] = nb
                pos[nb] = i
    return INF, parent


@njit(cache=True)
def dijkstra(moves, offs, costs, source, targets):
    """Distances from flat `source` to every free cell (inf if unreachable) and parents.

    Stops early once every cell in `targets` is settled (pass an empty array for a full
    field); the returned `settled` mask says which distances are final. Binary heap with
    lazy deletion, allocated once: a cell's distance drops at most once per settled
    neighbour, so there are at most 1 + cells * neighbours pushes (untouched memory of
    np.empty costs nothing).
    """
    n = moves.shape[0]
    nnb = offs.shape[0]
    dist = np.full(n, INF)
    parent = np.full(n, -1, np.int64)
    settled = np.zeros(n, np.bool_)
    want = np.zeros(n, np.bool_)
    remaining = 0
    for t in targets:
        if moves[t] != 0 and not want[t]:
            want[t] = True
            remaining += 1
    early = targets.shape[0] > 0
    cap = n * nnb + 1
    hk = np.empty(cap, np.float64)
    hv = np.empty(cap, np.int64)
    dist[source] = 0.0
    hk[0] = 0.0
    hv[0] = source
    size = 1
    while size > 0:
        cell = hv[0]
        size -= 1
        a1 = hk[size]
        av = hv[size]
        i = 0
        while True:
            c = 2 * i + 1
            if c >= size:
                break
            if c + 1 < size and hk[c + 1] < hk[c]:
                c += 1
            if hk[c] < a1:
                hk[i] = hk[c]
                hv[i] = hv[c]
                i = c
            else:
                break
        hk[i] = a1
        hv[i] = av
        if settled[cell]:
            continue
        settled[cell] = True
        if want[cell]:
            remaining -= 1
            if early and remaining == 0:
                break
        dc = dist[cell]
        mv = moves[cell]
        for j in range(nnb):
            if not (mv >> np.uint32(j)) & np.uint32(1):
                continue
            nb = cell + offs[j]
            if settled[nb]:
                continue
            nd = dc + costs[j]
            if nd < dist[nb]:
                dist[nb] = nd
                parent[nb] = cell
                i = size
                while i > 0:
                    p = (i - 1) >> 1
                    if nd < hk[p]:
                        hk[i] = hk[p]
                        hv[i] = hv[p]
                        i = p
                    else:
                        break
                hk[i] = nd
                hv[i] = nb
                size += 1
    return dist, parent, settled


@njit(cache=True)
def chain(parent, cell, root):
    """Flat cells from `cell` following parents up to `root` (inclusive); empty if broken."""
    n = 1
    c = cell
    while c != root:
        c = parent[c]
        if c < 0:
            return np.empty(0, np.int64)
        n += 1
    out = np.empty(n, np.int64)
    c = cell
    for i in range(n):
        out[i] = c
        c = parent[c]
    return out


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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
