"""Re-coverage: send the free UAVs to the optimal configuration for their number (V-D).

Whenever the set of free UAVs changes, the coverage table gives the optimal positions
for k UAVs (an injected `coverage(speeds) -> (k, dim)` callable, row r for the UAV with
speed speeds[r]); the UAVs are assigned to them by minimum total path length with the
Hungarian method (`scipy.optimize.linear_sum_assignment`) on path lengths from one
distance field per target point (k searches, not k*k). Coincident optimal positions
(Fig. 3) are separated first (geometry.spread) and the extra path length this costs is
reported. Ties between assignments go to the one with the shortest straight-line total,
which never has crossing straight segments. A `FieldCache` keeps the (complete) distance
fields of target points already used: the table's optimal points recur at every change of
the free set, and a field gives the same lengths and paths whether it is computed again
or not, so the cache changes nothing but the time.
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.optimize import linear_sum_assignment

from groundstation.dispatch.geometry import SeparationConfig, spread, to3
from groundstation.planning import DistanceField, PlannedPath, PlanningError, PlanningGrid
from groundstation.planning.path import SpeedsFn

CoverageFn = Callable[[np.ndarray], np.ndarray]
BIG = 1e9


@dataclass(frozen=True)
class Recoverage:
    """Assignment of free UAVs to coverage points and the paths to fly."""

    uavs: np.ndarray            # (k,) UAV indices
    targets: np.ndarray         # (k, 3) target of each of those UAVs, after separation
    paths: list[PlannedPath]    # path of each of those UAVs
    lengths: np.ndarray         # (k,) path lengths used in the assignment, m
    total_length: float         # their sum, m
    added_length: float         # change of the total path length caused by separating coincident points, m
    separated: int              # how many targets were moved apart
    added_cost: float | None = None   # change of the coverage cost (cost_fn), if a cost_fn was given


class FieldCache:
    """Complete distance fields by exact target point (a point on a cell corner 1e-12 m away
    may snap to another cell), the least recently used dropped beyond `size`."""

    def __init__(self, size: int = 128):
        self.size = size
        self._fields: OrderedDict[tuple, DistanceField] = OrderedDict()
        self.hits = 0
        self.misses = 0

    def get(self, grid: PlanningGrid, target: np.ndarray, snap: float) -> DistanceField:
        key = (tuple(float(v) for v in np.ravel(target)), snap)
        f = self._fields.get(key)
        if f is None:
            self.misses += 1
            f = DistanceField(grid, target, snap=snap, what="coverage position")
            self._fields[key] = f
            if len(self._fields) > self.size:
                self._fields.popitem(last=False)
        else:
            self.hits += 1
            self._fields.move_to_end(key)
        return f


def clusters(points: np.ndarray, tol: float) -> list[np.ndarray]:
    """Groups of indices whose points are (transitively) closer than `tol` (x-y and z)."""
    p = np.asarray(points, float)
    n = len(p)
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)
    for i, j in zip(*np.nonzero(np.triu(d < tol, 1))):
        parent[find(i)] = find(j)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    return [np.array(g) for g in groups.values()]


def separate(targets: np.ndarray, grid: PlanningGrid, sep: SeparationConfig,
             towards: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """Targets (k, 3) with every group closer than the safe distance spread apart.

    Returns the separated points and how many were moved.
    """
    t3 = to3(grid, targets)
    out = t3.copy()
    moved = 0
    min_d = sep.distance if sep.mode == "split" else sep.vertical
    for g in clusters(t3, min_d * (1 - 1e-9)):
        if len(g) < 2:
            continue
        out[g] = spread(t3[g].mean(axis=0), len(g), grid, sep, towards)
        moved += len(g)
    return out, moved


def length_matrix(grid: PlanningGrid, positions: np.ndarray, targets3: np.ndarray, snap: float,
                  keep: FieldCache | None = None) -> tuple[np.ndarray, list[DistanceField], np.ndarray]:
    """C[i, j]: path length from UAV i to target j (one distance field per distinct target,
    taken from `keep` when given).

    2-D arenas: horizontal geodesic length L and height change dz combine as
    sqrt(L^2 + dz^2), the length of a path whose height ramps linearly along it.
    Also returns the fields and the UAVs' flat cells (-1: not usable).
    """
    pos = np.atleast_2d(np.asarray(positions, float))
    cells = grid.locate_many(pos, max(snap, grid.inflation + grid.res))
    fields: list[DistanceField] = []
    cache: dict[tuple, DistanceField] = {}
    C = np.empty((len(pos), len(targets3)))
    for j, t in enumerate(targets3):
        key = tuple(np.round(grid.horizontal(t), 9))
        f = cache.get(key)
        if f is None:
            if keep is not None:
                f = keep.get(grid, t, snap)
            else:
                f = DistanceField(grid, t, towards_cells=cells, snap=snap, what="coverage position")
            cache[key] = f
        fields.append(f)
        L = f.lengths(pos, cells)
        if grid.dim == 2 and pos.shape[1] == 3:
            L = np.sqrt(L ** 2 + (pos[:, 2] - t[2]) ** 2)
        C[:, j] = L
    return C, fields, cells


def assign(C: np.ndarray, allowed: np.ndarray | None = None, straight: np.ndarray | None = None
           ) -> np.ndarray:
    """Column assigned to each row minimising the total of C (Hungarian method).

    `allowed[i, j]` False forbids a pair; `straight` (straight-line lengths) breaks ties:
    it is added scaled so the whole perturbation stays below 1e-6 m. Returns (n,) ints.
    """
    W = np.where(np.isfinite(C), C, BIG)
    if allowed is not None:
        W = np.where(allowed, W, BIG)
    if straight is not None and straight.size:
        W = W + 1e-6 * straight / (max(1.0, float(straight.max())) * len(C))
    rows, cols = linear_sum_assignment(W)
    out = np.empty(len(C), np.int64)
    out[rows] = cols
    return out


def recover(grid: PlanningGrid, uavs, positions, speeds, coverage: CoverageFn,
            sep: SeparationConfig | None = None, snap: float | None = None,
            speeds_fn: SpeedsFn | None = None,
            cost_fn: Callable[[np.ndarray], float] | None = None, keep: FieldCache | None = None) -> Recoverage:
    """Plan the move of free UAVs `uavs` (at `positions`, with `speeds`) to the optimal
    configuration `coverage(speeds)`; see the module docstring. PlanningError if a UAV
    cannot reach any coverage position it may take.

    `added_length` can be negative (split points may lie nearer the UAVs); pass
    `cost_fn(points (k, dim)) -> J` (e.g. the coverage cost for these UAVs' speeds, in
    the coverage table's row order) to also get the coverage-cost price of separating.
    """
    sep = sep or SeparationConfig()
    snap = grid.inflation + grid.res if snap is None else snap
    uavs = np.asarray(uavs, np.int64)
    pos = to3(grid, positions)
    spd = np.asarray(speeds, float)
    if len(uavs) == 0:
        return Recoverage(uavs, np.zeros((0, 3)), [], np.zeros(0), 0.0, 0.0, 0)
    raw = np.asarray(coverage(spd), float)
    if raw.shape != (len(uavs), grid.dim):
        raise PlanningError(f"re-coverage: coverage table gave shape {raw.shape}, expected ({len(uavs)}, {grid.dim})")
    targets, moved = separate(raw, grid, sep, towards=pos)
    allowed = np.isclose(spd[:, None], spd[None, :], rtol=1e-9, atol=1e-12)
    straight = np.linalg.norm(pos[:, None, :] - targets[None, :, :], axis=2)
    C, fields, cells = length_matrix(grid, pos, targets, snap, keep)
    col = assign(C, allowed, straight)
    rows = np.arange(len(uavs))
    lengths = C[rows, col]
    bad = ~np.isfinite(lengths) | ~allowed[rows, col]
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise PlanningError(f"re-coverage: UAV {int(uavs[i])} cannot reach any coverage position it may take")
    added = 0.0
    added_cost = 0.0 if cost_fn is not None else None
    if moved and cost_fn is not None:
        added_cost = float(cost_fn(targets[:, :grid.dim]) - cost_fn(raw))
    if moved:
        C0, _, _ = length_matrix(grid, pos, to3(grid, raw), snap, keep)
        col0 = assign(C0, allowed)
        added = float(lengths.sum() - C0[rows, col0].sum())
    paths = [fields[col[i]].path_from(pos[i], speeds_fn=speeds_fn, end_height=float(targets[col[i], 2]),
                                      cell=cells[i]) for i in rows]
    ends = np.array([p.goal for p in paths])
    return Recoverage(uavs, ends, paths, lengths, float(lengths.sum()), added, moved, added_cost)
