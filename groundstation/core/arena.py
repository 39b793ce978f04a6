"""The arena: an axis-aligned box in 1-D, 2-D or 3-D, a grid of cells, and box obstacles.

Follows ../shared/scenarios/FORMAT.md: origin at 0, cells tile the arena exactly, a cell
is free when its centre is not inside (or on the boundary of) any obstacle. All lengths
in metres. Pure data plus vectorised queries; no I/O.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class Box:
    """An axis-aligned obstacle, `min` < `max` per axis, metres."""

    min: list[float]
    max: list[float]

    def validate(self) -> None:
        if len(self.min) != len(self.max):
            raise ValueError(f"max: has {len(self.max)} entries but min has {len(self.min)}")
        for a, (lo, hi) in enumerate(zip(self.min, self.max)):
            if not lo < hi:
                raise ValueError(f"min: entry {a} ({lo}) must be below max ({hi})")


@dataclass(frozen=True)
class Arena:
    """Arena of `size` metres per axis on a grid of `resolution` metres, with obstacles."""

    size: list[float]
    resolution: float
    obstacles: list[Box] = field(default_factory=list)

    _aliases = {"obstacle": "obstacles"}

    def validate(self) -> None:
        if not 1 <= len(self.size) <= 3:
            raise ValueError(f"size: needs 1, 2 or 3 entries, got {len(self.size)}")
        if any(s <= 0 for s in self.size):
            raise ValueError("size: every entry must be positive")
        if self.resolution <= 0:
            raise ValueError("resolution: must be positive")
        for a, s in enumerate(self.size):
            cells = s / self.resolution
            if abs(cells - round(cells)) > 1e-6 * max(1.0, cells):
                raise ValueError(f"size: entry {a} ({s} m) is not a whole number of {self.resolution} m cells")
        cells = 1.0
        for s in self.size:
            cells *= s / self.resolution
        if cells > 4e6:
            raise ValueError(f"resolution: {self.resolution} m gives {cells:.3g} cells; at most 4 million are supported")
        for k, box in enumerate(self.obstacles):
            if len(box.min) != self.dim:
                raise ValueError(f"obstacle[{k}].min: needs {self.dim} entries, got {len(box.min)}")
            for a in range(self.dim):
                if not (0 <= box.min[a] < box.max[a] <= self.size[a]):
                    raise ValueError(f"obstacle[{k}]: must lie inside the arena (0 <= min < max <= size) on axis {a}")
        if not self.free_mask.any():
            raise ValueError("obstacle: free space is empty")

    # ---- grid -------------------------------------------------------------------------
    @property
    def dim(self) -> int:
        return len(self.size)

    @cached_property
    def shape(self) -> tuple[int, ...]:
        """Cells per axis."""
        return tuple(int(round(s / self.resolution)) for s in self.size)

    @cached_property
    def axes(self) -> list[np.ndarray]:
        """Cell-centre coordinates along each axis."""
        return [(np.arange(n) + 0.5) * self.resolution for n in self.shape]

    @cached_property
    def centres(self) -> np.ndarray:
        """All cell centres, shape (prod(shape), dim), C order (last axis fastest)."""
        grids = np.meshgrid(*self.axes, indexing="ij")
        return np.stack([g.ravel() for g in grids], axis=1)

    @cached_property
    def free_mask(self) -> np.ndarray:
        """Boolean grid of `shape`: True where the cell centre is outside every obstacle."""
        return ~self.in_obstacle(self.centres).reshape(self.shape)

    @property
    def cell_volume(self) -> float:
        return float(self.resolution ** self.dim)

    # ---- point queries (vectorised: points of shape (..., dim)) ---------------------------
    def in_obstacle(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """True where a point is inside or on the boundary of an obstacle grown by `margin`."""
        pts = np.asarray(points, dtype=float)
        hit = np.zeros(pts.shape[:-1], dtype=bool)
        for box in self.obstacles:
            lo = np.asarray(box.min) - margin
            hi = np.asarray(box.max) + margin
            hit |= np.all((pts >= lo) & (pts <= hi), axis=-1)
        return hit

    def inside(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """True where a point lies in the arena box shrunk by `margin`."""
        pts = np.asarray(points, dtype=float)
        size = np.asarray(self.size)
        return np.all((pts >= margin) & (pts <= size - margin), axis=-1)

    def is_free(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Inside the arena and outside every obstacle (both with `margin`)."""
        return self.inside(points, margin) & ~self.in_obstacle(points, margin)

    def cell_of(self, points: np.ndarray) -> np.ndarray:
        """Integer grid index of each point, shape (..., dim), clipped into the grid."""
        idx = np.floor(np.asarray(points, dtype=float) / self.resolution).astype(int)
        return np.clip(idx, 0, np.asarray(self.shape) - 1)

    def centre_of(self, index: np.ndarray) -> np.ndarray:
        """Cell centre in metres of integer grid index/indices (..., dim)."""
        return (np.asarray(index) + 0.5) * self.resolution
