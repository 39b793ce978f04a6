"""The coverage cost J (FORMAT.md; report eq. 1, 2, 17) and its gradient (eq. 4-5, 18-20).

J(p) = sum_m sum_j W_m[j] * mmin_m( f(d(q_j, p_i) / speed_i) ),  W_m[j] = sum over the
classes with that m of w_c * phi_c(q_j) * cell volume, with the report's eq. 1 choice of f:
`objective` "squared" (default, f(x) = x^2, the report's eq. 4-5): dJ/dp_k = sum_m
sum_{j in Z_k^m} W_m[j] * 2 d(q_j, p_k) / speed_k^2 * grad_p d (eq. 18d, 20); "mean"
(f(x) = x, the expected waiting time itself, the k-median form): dJ/dp_k = sum W_m[j] /
speed_k * grad_p d, a sum of unit vectors with no closed-form centroid (the optimiser takes
Weiszfeld steps, see optimise.py). `CoverageProblem` holds the cells, the per-level weights,
the precomputed geodesic visibility and the objective; all functions are pure and
vectorised over cells and UAVs.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from groundstation.core.arena import Arena
from groundstation.coverage.density import free_points, level_weights
from groundstation.coverage.geodesic import Geometry
from groundstation.coverage.kernels import fused_kernel
from groundstation.coverage.scenario import Scenario


@dataclass(frozen=True, eq=False)
class CoverageProblem:
    """Cells (N, dim), levels m (L,), weights W (L, N), geometry and cell->node visibility,
    and the objective: "squared" (E[T^2], the report's) or "mean" (E[T])."""

    arena: Arena
    points: np.ndarray
    levels: tuple[int, ...]
    weights: np.ndarray
    geometry: Geometry
    vis: np.ndarray
    events: tuple = ()
    objective: Literal["squared", "mean"] = "squared"

    @classmethod
    def from_scenario(cls, scenario: Scenario, k: int | None = None,
                      node_spacing: float | None = None, objective: str | None = None) -> "CoverageProblem":
        """Problem for `scenario`; with `k` UAVs available, classes with m > k are clamped to k.
        `objective` overrides the scenario's."""
        return cls.from_arena(scenario.arena, scenario.events, k, node_spacing, objective or scenario.objective)

    @classmethod
    def from_arena(cls, arena: Arena, events, k: int | None = None,
                   node_spacing: float | None = None, objective: str = "squared") -> "CoverageProblem":
        if objective not in ("squared", "mean"):
            raise ValueError(f"objective: must be 'squared' or 'mean', got {objective!r}")
        pts = free_points(arena)
        levels, W = level_weights(pts, list(events), k)
        geo = Geometry.from_arena(arena, node_spacing)
        return cls(arena, pts, tuple(levels), W, geo, geo.visibility(pts), tuple(events),
                   "mean" if objective == "mean" else "squared")

    def with_objective(self, objective: str) -> "CoverageProblem":
        """The same cells and geometry under another objective."""
        if objective not in ("squared", "mean"):
            raise ValueError(f"objective: must be 'squared' or 'mean', got {objective!r}")
        if objective == self.objective:
            return self
        return replace(self, objective="mean" if objective == "mean" else "squared")

    def for_fleet_size(self, k: int) -> "CoverageProblem":
        """Same cells and geometry, levels clamped to k UAVs (m > k waits for the k-th)."""
        if max(self.levels) <= k:
            return self
        levels, W = level_weights(self.points, list(self.events), k)
        return replace(self, levels=tuple(levels), weights=W)

    def coarsened(self, factor: int) -> "CoverageProblem":
        """Aggregate factor^dim blocks of cells into one (weights summed; the block's
        representative is its free cell nearest the block mean). For multi-start screening."""
        if factor <= 1:
            return self
        idx = self.arena.cell_of(self.points) // factor
        _, block = np.unique(idx, axis=0, return_inverse=True)
        block = block.ravel()
        nb = block.max() + 1
        cnt = np.bincount(block, minlength=nb)
        sums = np.stack([np.bincount(block, self.points[:, a], nb) for a in range(self.points.shape[1])], 1)
        mean = sums / cnt[:, None]
        dev = np.sum((self.points - mean[block]) ** 2, axis=1)
        order = np.lexsort((dev, block))
        first = order[np.r_[0, np.flatnonzero(np.diff(block[order])) + 1]]
        pts = self.points[first]
        W = np.stack([np.bincount(block, w, nb) for w in self.weights])
        return replace(self, points=pts, weights=W, vis=self.geometry.visibility(pts))

    @property
    def max_level(self) -> int:
        return max(self.levels)

    @property
    def dim(self) -> int:
        return self.points.shape[1]


@dataclass(frozen=True)
class Evaluation:
    """Everything one pass over the cells gives: J, dJ/dp, ranks and the Lloyd targets."""

    cost: float
    grad: np.ndarray        # (n, dim)
    ranks: np.ndarray       # (N, M) UAV index of the 1st..M-th closest (travel time)
    target: np.ndarray      # (n, dim) squared: p - grad / (2 * mass), the weighted geodesic centroid;
    #                         mean: p - grad / mass, the Weiszfeld point of the last bends
    mass: np.ndarray        # (n,) squared: sum of W / speed^2 over the UAV's regions;
    #                         mean: sum of W / (speed * max(last leg, half a cell))


def evaluate(problem: CoverageProblem, positions: np.ndarray, speeds: np.ndarray,
             M: int | None = None) -> Evaluation:
    """J (eq. 1/17), gradient (eq. 18d/20), ranks (Z_i^m, m <= M, default the largest
    level) and centroid (squared) or Weiszfeld (mean) targets, in one pass over the cells."""
    P = np.asarray(positions, dtype=float).reshape(-1, problem.dim)
    s = np.asarray(speeds, dtype=float).reshape(-1)
    if len(s) != len(P):
        raise ValueError(f"speeds: {len(s)} entries for {len(P)} positions")
    if not np.all(np.isfinite(P)):
        raise ValueError("positions: must be finite")
    M = min(max(problem.max_level, M or 1), len(P))
    P = np.ascontiguousarray(P)
    mean = problem.objective == "mean"
    dp, last, nodes, lo, hi, pred, elo, ehi = problem.geometry.kernel_args(P)
    c, grad, mass, rk = fused_kernel(problem.points, problem.vis, P, s, np.asarray(problem.levels, dtype=np.int64),
                                     problem.weights, M, dp, last, nodes, lo, hi, pred, elo, ehi, 1 if mean else 2,
                                     0.5 * problem.arena.resolution)
    safe = np.where(mass > 0, mass, 1.0)
    target = np.where(mass[:, None] > 0, P - grad / ((1.0 if mean else 2.0) * safe[:, None]), P)
    return Evaluation(float(c), grad, rk, target, mass)


def cost(problem: CoverageProblem, positions: np.ndarray, speeds: np.ndarray) -> float:
    """FORMAT.md's J: s^2 (objective "squared") or s ("mean")."""
    return evaluate(problem, positions, speeds).cost


def gradient(problem: CoverageProblem, positions: np.ndarray, speeds: np.ndarray) -> np.ndarray:
    """dJ/dp (n, dim), eq. 18d with eq. 20 (mean: f'(x) = 1 in place of 2x)."""
    return evaluate(problem, positions, speeds).grad


def ranks(problem: CoverageProblem, positions: np.ndarray, speeds: np.ndarray,
          M: int | None = None) -> np.ndarray:
    """(N, M) index of each free cell's 1st..M-th closest UAV in travel time (Z_i^m);
    M defaults to the largest level (at least `M` if given, at most n)."""
    return evaluate(problem, positions, speeds, M).ranks
