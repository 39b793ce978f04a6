"""The coverage cost J (FORMAT.md; report eq. 1, 2, 17) and its gradient (eq. 4-5, 18-20).

J(p) = sum_m sum_j W_m[j] * mmin_m( d(q_j, p_i)^2 / speed_i^2 ),  W_m[j] = sum over the
classes with that m of w_c * phi_c(q_j) * cell volume. dJ/dp_k = sum_m sum_{j in Z_k^m}
W_m[j] * 2 d(q_j, p_k) / speed_k^2 * grad_p d (eq. 18d, 20). `CoverageProblem` holds the
cells, the per-level weights and the precomputed geodesic visibility; all functions are
pure and vectorised over cells and UAVs.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from groundstation.core.arena import Arena
from groundstation.coverage.density import free_points, level_weights
from groundstation.coverage.geodesic import Geometry
from groundstation.coverage.kernels import fused_kernel
from groundstation.coverage.scenario import Scenario


@dataclass(frozen=True, eq=False)
class CoverageProblem:
    """Cells (N, dim), levels m (L,), weights W (L, N), geometry and cell->node visibility."""

    arena: Arena
    points: np.ndarray
    levels: tuple[int, ...]
    weights: np.ndarray
    geometry: Geometry
    vis: np.ndarray
    events: tuple = ()

    @classmethod
    def from_scenario(cls, scenario: Scenario, k: int | None = None,
                      node_spacing: float | None = None) -> "CoverageProblem":
        """Problem for `scenario`; with `k` UAVs available, classes with m > k are clamped to k."""
        return cls.from_arena(scenario.arena, scenario.events, k, node_spacing)

    @classmethod
    def from_arena(cls, arena: Arena, events, k: int | None = None,
                   node_spacing: float | None = None) -> "CoverageProblem":
        pts = free_points(arena)
        levels, W = level_weights(pts, list(events), k)
        geo = Geometry.from_arena(arena, node_spacing)
        return cls(arena, pts, tuple(levels), W, geo, geo.visibility(pts), tuple(events))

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
    target: np.ndarray      # (n, dim) p - grad / (2 * mass): weighted geodesic centroid
    mass: np.ndarray        # (n,) sum of W / speed^2 over the UAV's regions


def evaluate(problem: CoverageProblem, positions: np.ndarray, speeds: np.ndarray,
             M: int | None = None) -> Evaluation:
    """J (eq. 1/17), gradient (eq. 18d/20), ranks (Z_i^m, m <= M, default the largest
    level) and centroid targets, in one pass over the cells."""
    P = np.asarray(positions, dtype=float).reshape(-1, problem.dim)
    s = np.asarray(speeds, dtype=float).reshape(-1)
    if len(s) != len(P):
        raise ValueError(f"speeds: {len(s)} entries for {len(P)} positions")
    if not np.all(np.isfinite(P)):
        raise ValueError("positions: must be finite")
    M = min(max(problem.max_level, M or 1), len(P))
    P = np.ascontiguousarray(P)
    c, grad, mass, rk = fused_kernel(problem.points, problem.vis, P, s, np.asarray(problem.levels, dtype=np.int64),
                               problem.weights, M, *problem.geometry.kernel_args(P))
    safe = np.where(mass > 0, mass, 1.0)
    target = np.where(mass[:, None] > 0, P - grad / (2.0 * safe[:, None]), P)
    return Evaluation(float(c), grad, rk, target, mass)


def cost(problem: CoverageProblem, positions: np.ndarray, speeds: np.ndarray) -> float:
    """FORMAT.md's J in s^2."""
    return evaluate(problem, positions, speeds).cost


def gradient(problem: CoverageProblem, positions: np.ndarray, speeds: np.ndarray) -> np.ndarray:
    """dJ/dp (n, dim), eq. 18d with eq. 20."""
    return evaluate(problem, positions, speeds).grad


def ranks(problem: CoverageProblem, positions: np.ndarray, speeds: np.ndarray,
          M: int | None = None) -> np.ndarray:
    """(N, M) index of each free cell's 1st..M-th closest UAV in travel time (Z_i^m);
    M defaults to the largest level (at least `M` if given, at most n)."""
    return evaluate(problem, positions, speeds, M).ranks
