"""Optimisers for the coverage cost: the fast one (Lloyd-type with line search, multi-start
on a coarse grid then polished on the full grid) and the report's Algorithm 3 baseline.

Fast step (eq. 5 / 19 solved for the stationary point): each UAV moves towards the
weighted geodesic centroid of its responsibility region U_m Z_i^m,
p_i <- p_i + alpha * (c_i - p_i), c_i = p_i - grad_i J / (2 sum_{Z_i} W / s_i^2),
which is the exact minimiser of the region-wise quadratic in the Euclidean case; alpha
grows by 1.5x after a success (up to 2) and halves until J decreases; positions are
projected to free space. Stops when an accepted step lowers J by less than `tol` (relative)
or no step size lowers it. J is not convex: `restarts` random starts (seeded, drawn from
the event density) are screened on a coarse grid (about COARSE_CELLS cells), the best
POLISH distinct ones are polished (on big grids first ranked on a 2x coarser grid, then
only the best is polished on the full grid).
"""
from __future__ import annotations

import time

import numpy as np

from groundstation.coverage.cost import CoverageProblem, Evaluation, evaluate
from groundstation.coverage.result import CoverageResult, random_starts

COARSE_CELLS = 1500      # screening grid size target
POLISH = 3               # distinct coarse optima polished on the full grid


def margin_of(problem: CoverageProblem) -> float:
    return 1e-3 * problem.arena.resolution


def lloyd(problem: CoverageProblem, speeds: np.ndarray, start: np.ndarray,
          tol: float = 1e-7, max_iter: int = 300, target_cost: float = -np.inf
          ) -> tuple[np.ndarray, Evaluation, np.ndarray, int]:
    """One start of the fast optimiser. Returns positions, evaluation, path, evaluations.
    Converged when every UAV is within 1e-4 cells of its centroid target, or when a plain
    (alpha <= 1) step lowers J by less than `tol` (relative; an over-relaxed step that
    jumps across the optimum can lower J only a little far from it, so after one the next
    step is tried plainly before stopping).
    Stops early once J <= `target_cost` (used to time it against a baseline's result)."""
    geo, margin = problem.geometry, margin_of(problem)
    xtol = 1e-4 * problem.arena.resolution
    P = geo.project(start, margin)
    ev = evaluate(problem, P, speeds)
    path, evals, alpha = [P], 1, 1.0
    for _ in range(max_iter):
        step = ev.target - P
        if np.sqrt(np.max(np.sum(step * step, axis=1))) < xtol:
            break
        a = min(2.0, alpha * 1.5)
        accepted = None
        while a > 1e-3:
            Pn = geo.project(P + a * step, margin)
            en = evaluate(problem, Pn, speeds)
            evals += 1
            if en.cost < ev.cost:
                accepted = (Pn, en)
                break
            a *= 0.5
        if accepted is None:
            break
        rel = (ev.cost - accepted[1].cost) / max(ev.cost, 1e-300)
        (P, ev), alpha = accepted, a
        path.append(P)
        if ev.cost <= target_cost or (rel < tol and a <= 1.0):
            break
        if rel < tol:                  # small gain from an over-relaxed step: check plainly
            alpha = 1.0 / 1.5
    return P, ev, np.asarray(path), evals


def coarse_factor(problem: CoverageProblem) -> int:
    f = 1
    while len(problem.points) / f ** problem.dim > COARSE_CELLS:
        f += 1
    return f


def optimise_fast(problem: CoverageProblem, speeds, start=None, restarts: int = 32,
                  seed: int | None = 0, tol: float = 1e-6) -> CoverageResult:
    """Multi-start fast optimiser (module doc). `start` (n, dim), if given, is one start."""
    t0 = time.perf_counter()
    speeds = np.asarray(speeds, dtype=float)
    n = len(speeds)
    starts = random_starts(problem, n, max(restarts, 1), seed)
    if start is not None:
        starts = np.concatenate([np.asarray(start, dtype=float)[None], starts[:-1]])
    f = coarse_factor(problem)
    coarse = problem.coarsened(f)
    runs, evals = [], 0
    for s in starts:
        P, ev, path, k = lloyd(coarse, speeds, s, tol=1e-4, max_iter=150)
        runs.append((ev.cost, P, path))
        evals += k
    runs.sort(key=lambda r: r[0])
    chosen: list = []
    for c, P, path in runs:
        if all(abs(c - c2) > 1e-4 * c2 for c2, _, _ in chosen):
            chosen.append((c, P, path))
        if len(chosen) == POLISH:
            break
    if coarse is problem:
        chosen = chosen[:1]
    elif f >= 4:                 # big grids: rank the candidates on a 2x grid, polish one
        mid = problem.coarsened(2)
        ranked = []
        for _, P, path in chosen:
            Pm, ev, mpath, k = lloyd(mid, speeds, P, tol=1e-5)
            evals += k
            ranked.append((ev.cost, Pm, np.concatenate([path, mpath])))
        chosen = [min(ranked, key=lambda r: r[0])]
    best: tuple[float, np.ndarray, np.ndarray] | None = None
    for _, P, path in chosen:
        Pf, ev, fpath, k = lloyd(problem, speeds, P, tol=tol)
        evals += k
        if best is None or ev.cost < best[0]:
            best = (ev.cost, Pf, np.concatenate([path, fpath]))
    assert best is not None  # at least one run to polish
    return CoverageResult(best[1], best[0], best[2], evals, time.perf_counter() - t0,
                          [r[2] for r in runs], "fast")


def optimise(problem: CoverageProblem, speeds, start=None, method: str = "fast",
             restarts: int | None = None, seed: int | None = 0, **kw) -> CoverageResult:
    """Minimise J over the positions. method "fast" (default) or "algorithm3" (baseline)."""
    if method == "fast":
        return optimise_fast(problem, speeds, start, 32 if restarts is None else restarts, seed, **kw)
    if method == "algorithm3":
        from groundstation.coverage.algorithm3 import optimise_algorithm3
        return optimise_algorithm3(problem, speeds, start, 1 if restarts is None else restarts, seed, **kw)
    raise ValueError(f"method: must be 'fast' or 'algorithm3', got {method!r}")
