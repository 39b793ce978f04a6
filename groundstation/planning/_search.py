"""Compiled graph-search kernels on a padded, flattened occupancy grid (section IV-B).

The grid is padded by one blocked cell on every side, so a neighbour's flat index is
`cell + offset` with no bounds checks. A move along a diagonal is allowed only when all
cells of the hypercube it spans are free (no corner cutting), which keeps straight
segments between cell centres clear of the inflated boxes (see grid.py).

Kernels: A* with the exact N-D octile heuristic, Dijkstra from one source with early
stop once given cells are settled, parent-chain extraction. Geometry kernels (smoothing,
point classification) are in `geometry.py`.
"""
from __future__ import annotations

import numpy as np
from numba import njit

INF = np.inf
SQ2 = np.sqrt(2.0)
SQ3 = np.sqrt(3.0)


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
def _key(f):
    return np.floor(f * 1e9 + 0.5) * 1e-9


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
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
