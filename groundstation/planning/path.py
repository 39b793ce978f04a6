"""A* paths in metres: search, smoothing and the velocity profile (IV-B, Appendix C-C).

`plan(grid, start, goal)` runs A* (8-connected in 2-D, 26-connected in 3-D) between the
cells of two points, turns the cell chain into metres, keeps only its turning points,
shortcuts it by line of sight against the inflated obstacles, and returns waypoints with
3 coordinates (2-D arenas: z ramps linearly along the path from the start's height to
the goal's, both defaulting to the configured altitude). A `speeds_fn(waypoints) ->
speeds` callable, e.g. the curvature profile of eq. 16, attaches desired speeds.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from groundstation.planning import _search, geometry
from groundstation.planning.grid import PlanningError, PlanningGrid

SpeedsFn = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class PlannedPath:
    """Waypoints (k, 3) in metres from start to goal, with lengths and optional speeds."""

    waypoints: np.ndarray
    length: float           # length of the waypoint polyline (3-D), metres
    grid_length: float      # optimal grid path length between the two cells, metres
    speeds: np.ndarray | None = None   # what `speeds_fn` gave, e.g. one speed per segment, m/s

    @property
    def goal(self) -> np.ndarray:
        return self.waypoints[-1]


def polyline_length(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) if len(points) > 1 else 0.0


def _height(grid: PlanningGrid, p: np.ndarray) -> float:
    if grid.dim == 3:
        return float(p[2])
    return float(p[2]) if p.shape[-1] == 3 else grid.config.altitude


def shortest_cells(grid: PlanningGrid, start_cell: int, goal_cell: int) -> tuple[float, np.ndarray]:
    """A* between two flat cells: (length in metres, flat cells start..goal)."""
    if start_cell == goal_cell:
        return 0.0, np.array([start_cell], np.int64)
    cost, parent = _search.astar(grid.moves, grid.offs, grid.costs, grid.strides,
                                 start_cell, goal_cell, grid.res)
    if not np.isfinite(cost):
        return float("inf"), np.empty(0, np.int64)
    return float(cost), _search.chain(parent, goal_cell, start_cell)[::-1].copy()


def cells_to_path(grid: PlanningGrid, start, goal, cells: np.ndarray, grid_length: float,
                  smooth: bool | None = None, speeds_fn: SpeedsFn | None = None) -> PlannedPath:
    """Metres waypoints for a flat-cell chain from `start` to `goal` (the exact points)."""
    s = np.asarray(start, float)
    g = np.asarray(goal, float)
    hs = np.ascontiguousarray(grid.horizontal(s), dtype=float)
    hg = np.ascontiguousarray(grid.horizontal(g), dtype=float)
    do_smooth = bool(grid.config.smooth if smooth is None else smooth)
    pts = geometry.polyline_of_cells(np.asarray(cells, np.int64), grid.strides, grid.res, hs, hg,
                                    grid.box_lo, grid.box_hi, do_smooth)
    if grid.dim == 2:
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        frac = arc / arc[-1] if arc[-1] > 0 else np.zeros_like(arc)
        z0, z1 = _height(grid, s), _height(grid, g)
        pts = np.column_stack([pts, z0 + (z1 - z0) * frac])
    wps = np.ascontiguousarray(pts)
    speeds = None if speeds_fn is None else np.asarray(speeds_fn(wps), float)
    return PlannedPath(wps, polyline_length(wps), float(grid_length), speeds)


def plan(grid: PlanningGrid, start, goal, *, snap: float = 0.0, smooth: bool | None = None,
         speeds_fn: SpeedsFn | None = None) -> PlannedPath:
    """Shortest collision-free path from `start` to `goal` (A*, IV-B), smoothed (App. C-C).

    Points have `grid.dim` or 3 coordinates. Raises PlanningError when either point is
    outside the arena, inside an inflated obstacle (unless a free cell is within `snap`
    metres, which is then used) or when no path connects them.
    """
    s_cell = grid.locate(start, "start", snap)
    g_cell = grid.locate(goal, "goal", snap)
    length, cells = shortest_cells(grid, s_cell, g_cell)
    if not np.isfinite(length):
        raise PlanningError(f"no path from start {_pt(start)} to goal {_pt(goal)}: they are separated by obstacles")
    s = np.asarray(start, float)
    g = np.asarray(goal, float)
    if snap > 0:   # snapped points: fly to the snapped cell centre instead
        s = _snapped(grid, s, s_cell)
        g = _snapped(grid, g, g_cell)
    return cells_to_path(grid, s, g, cells, length, smooth, speeds_fn)


def _snapped(grid: PlanningGrid, p: np.ndarray, cell: int) -> np.ndarray:
    h = grid.horizontal(p)
    if grid.point_clear(h[None])[0] and int(grid.flat_of_index(grid.arena.cell_of(h))) == cell:
        return p
    c = grid.centres_of_flat(cell)
    return np.concatenate([c, p[grid.dim:]]) if p.shape[-1] > grid.dim else c


def _pt(p) -> str:
    return "(" + ", ".join(f"{float(v):.3f}" for v in np.ravel(p)) + ")"


def warm_up(grid: PlanningGrid) -> None:
    """Plan once between the grid's first and last free cells, so that the search and smoothing
    kernels are loaded (numba's cache) before a loop needs them: the first plan of a process
    takes ~85 ms, a failsafe's first return path would otherwise cost a 100 Hz loop 8 deadlines."""
    free = np.flatnonzero(grid.flat_free)
    if len(free) < 2:
        return
    for a, b in ((free[0], free[-1]), (free[-1], free[0])):
        ends = [np.append(grid.centres_of_flat(c), 1.0) if grid.dim == 2 else grid.centres_of_flat(c) for c in (a, b)]
        try:
            plan(grid, ends[0], ends[1], snap=grid.res * 2)
            return
        except PlanningError:  # the corners are cut off from each other: the kernels ran all the same
            pass


def path_clear(grid: PlanningGrid, waypoints: np.ndarray) -> bool:
    """True when every segment of the (horizontal part of the) waypoints avoids the
    inflated obstacles and stays inside the walls: the check the tests rely on."""
    h = np.ascontiguousarray(grid.horizontal(waypoints))
    if not grid.point_clear(h).all():
        return False
    return all(geometry.segment_clear(h[i], h[i + 1], grid.box_lo, grid.box_hi) for i in range(len(h) - 1))


__all__ = ["PlannedPath", "PlanningError", "plan", "shortest_cells", "cells_to_path", "path_clear",
           "polyline_length", "SpeedsFn"]
