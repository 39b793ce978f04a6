"""What a coverage optimiser returns, and the seeded random starts every optimiser begins from."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from groundstation.coverage.cost import CoverageProblem


@dataclass
class CoverageResult:
    """Best configuration found. `history`: (iters, n, dim) path of the winning start;
    `paths`: one such path per start; `iterations`: cost evaluations over all starts."""

    positions: np.ndarray
    cost: float
    history: np.ndarray
    iterations: int
    seconds: float
    paths: list[np.ndarray] = field(default_factory=list)
    method: str = "fast"


def random_starts(problem: CoverageProblem, n: int, count: int, seed: int | None) -> np.ndarray:
    """(count, n, dim) starts: cells drawn from half event density, half uniform, jittered."""
    rng = np.random.default_rng(seed)
    w = problem.weights.sum(axis=0)
    w = 0.5 * w / w.sum() + 0.5 / len(w)
    idx = rng.choice(len(w), size=(count, n), p=w)
    jitter = (rng.random((count, n, problem.dim)) - 0.5) * problem.arena.resolution
    return problem.points[idx] + jitter
