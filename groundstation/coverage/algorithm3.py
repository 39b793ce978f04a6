"""The report's Appendix A baseline: Algorithm 2 (graph tessellation + control integral)
and Algorithm 3 (m-th closest regions, one graph-neighbour step per iteration).

Graph G: the free grid cells, edges to the 3^dim - 1 neighbours (8 in 2-D) between free
cells, cost = Euclidean edge length. Algorithm 2 yields per UAV k the graph distance
g_k(q), the first step s of the shortest path from p_k towards q, hence the unit tangent
z = (P(s) - P(p_k)) / |.|, and I(q) = g(q) z phi(q) (line 26, eta = identity). With unequal
speeds the regions are multiplicatively weighted (t = g / speed), which a single
multi-source sweep cannot produce (a slow UAV's disc shadows the fast one's paths), so the
sweep runs once per UAV and each cell takes argmin_k g_k / speed_k: identical to the
multi-source sweep for equal speeds. The regions of Algorithm 3 lines 7-24 are the m-th
closest sets (`tessellation.recursive_tessellation` is that construction; its equality
with the rank order is tested). Line 26: p_k' = argmax over graph neighbours u of
unit(u - p_k) . I_k (objective "mean", f(x) = x: I(q) = z phi(q), the derivative of f
being 1 instead of 2g). The step always moves, so the run ends when a configuration
repeats (a limit cycle at grid resolution); the result is the cheapest configuration of
that cycle by the exact J.
"""
from __future__ import annotations

import time
from itertools import product

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from groundstation.coverage.cost import CoverageProblem, evaluate
from groundstation.coverage.result import CoverageResult, random_starts
from groundstation.coverage.tessellation import ranks_from_times


class GridGraph:
    """Free cells of the problem's arena as graph vertices (same order as problem.points)."""

    def __init__(self, problem: CoverageProblem):
        arena = problem.arena
        shape = np.asarray(arena.shape)
        free = arena.free_mask
        flat_free = free.ravel()
        vid = np.full(flat_free.shape, -1)
        vid[flat_free] = np.arange(flat_free.sum())
        cells = np.argwhere(free)                                # same C order as free_points
        rows, cols, lens = [], [], []
        self.offsets = np.array([o for o in product((-1, 0, 1), repeat=arena.dim) if any(o)])
        for off in self.offsets:
            nb = cells + off
            ok = np.all((nb >= 0) & (nb < shape), axis=1)
            tgt = np.full(len(cells), -1)
            tgt[ok] = vid[np.ravel_multi_index(nb[ok].T, tuple(shape))]
            ok &= tgt >= 0
            rows.append(np.flatnonzero(ok))
            cols.append(tgt[ok])
            lens.append(np.full(ok.sum(), np.linalg.norm(off) * arena.resolution))
        r, c, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(lens)
        self.matrix = csr_matrix((w, (r, c)), shape=(len(cells), len(cells)))
        self.points = problem.points
        self._nbr_ptr = self.matrix.indptr
        self._nbr_idx = self.matrix.indices

    def neighbours_of(self, v: int) -> np.ndarray:
        return self._nbr_idx[self._nbr_ptr[v]:self._nbr_ptr[v + 1]]

    def vertex_of(self, positions: np.ndarray) -> np.ndarray:
        """Nearest free cell (vertex) to each position."""
        d = ((self.points[None, :, :] - np.asarray(positions)[:, None, :]) ** 2).sum(-1)
        return np.argmin(d, axis=1)


def tessellation_computation(graph: GridGraph, sources: np.ndarray):
    """Algorithm 2 sweeps from each source vertex: g (k, N) and unit first-step tangents z."""
    g, pred = dijkstra(graph.matrix, indices=sources, return_predecessors=True)
    N = g.shape[1]
    z = np.zeros(g.shape + (graph.points.shape[1],))
    for row, src in enumerate(sources):
        p = pred[row].copy()
        reach = p >= 0
        up = np.arange(N)
        # up[q] = parent unless the parent is the source: then q is the first step s
        up[reach] = np.where(p[reach] == src, np.flatnonzero(reach), p[reach])
        for _ in range(64):                       # pointer doubling to the depth-1 ancestor
            nxt = up[up]
            if np.array_equal(nxt, up):
                break
            up = nxt
        vec = graph.points[up] - graph.points[src]
        norm = np.linalg.norm(vec, axis=1)
        ok = reach & (norm > 0)
        z[row, ok] = vec[ok] / norm[ok, None]
    return g, z


def position_computation(graph: GridGraph, problem: CoverageProblem, v: np.ndarray,
                         speeds: np.ndarray) -> np.ndarray:
    """Algorithm 3: one neighbour step per UAV along its control integral I_k."""
    g, z = tessellation_computation(graph, v)
    n = len(v)
    M = min(problem.max_level, n)
    rk = ranks_from_times((g / speeds[:, None]).T ** 2, M)
    I = np.zeros((n, problem.dim))  # noqa: E741 (the report's I_i of Algorithm 3)
    rows = np.arange(g.shape[1])
    for m, W in zip(problem.levels, problem.weights):
        k = rk[:, min(m, n) - 1]
        lever = g[k, rows] if problem.objective == "squared" else np.ones(len(rows))   # f'(g) / 2, f = x^2 or x
        contrib = lever[:, None] * z[k, rows] * W[:, None]      # line 26: g z phi (mean: z phi)
        contrib[~np.isfinite(contrib)] = 0.0
        for a in range(problem.dim):
            I[:, a] += np.bincount(k, contrib[:, a], n)
    out = v.copy()
    for i in range(n):                                  # line 25-27, n small
        nb = graph.neighbours_of(v[i])
        if not len(nb):
            continue
        dirs = graph.points[nb] - graph.points[v[i]]
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        out[i] = nb[np.argmax(dirs @ I[i])]
    return out


def run_algorithm3(problem: CoverageProblem, speeds, start, max_iter: int = 2000):
    """Iterate Algorithm 3 from `start` until a configuration repeats or max_iter."""
    graph = GridGraph(problem)
    speeds = np.asarray(speeds, dtype=float)
    v = graph.vertex_of(np.asarray(start, dtype=float))
    seen = {tuple(v): 0}
    path = [v]
    for it in range(1, max_iter + 1):
        v = position_computation(graph, problem, v, speeds)
        key = tuple(v)
        path.append(v)
        if key in seen:
            cycle = path[seen[key]:-1]
            break
        seen[key] = it
    else:
        cycle = path[-1:]
    costs = [evaluate(problem, problem.points[c], speeds).cost for c in cycle]
    best = cycle[int(np.argmin(costs))]
    return problem.points[best], float(min(costs)), np.asarray([problem.points[p] for p in path])


def optimise_algorithm3(problem: CoverageProblem, speeds, start=None, restarts: int = 1,
                        seed: int | None = 0, max_iter: int = 2000) -> CoverageResult:
    """Algorithm 3 from `start` (or random starts), best over `restarts` starts."""
    t0 = time.perf_counter()
    n = len(speeds)
    starts = random_starts(problem, n, max(restarts, 1), seed)
    if start is not None:
        starts = np.concatenate([np.asarray(start, dtype=float)[None], starts[:-1]])
    best: tuple[float, np.ndarray, np.ndarray] | None = None
    paths: list[np.ndarray] = []
    iters = 0
    for s in starts:
        P, c, path = run_algorithm3(problem, speeds, s, max_iter)
        paths.append(path)
        iters += len(path) - 1
        if best is None or c < best[0]:
            best = (c, P, path)
    assert best is not None  # at least one start
    return CoverageResult(best[1], best[0], best[2], iters, time.perf_counter() - t0, paths, "algorithm3")
