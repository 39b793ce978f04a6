"""Distance field from one source point: every cell's shortest path length to it (IV-B).

One Dijkstra search from an event (or a coverage target) gives the path length of every
UAV to it, and, through the parent pointers, each UAV's path, so dispatch and
re-coverage never run one A* per UAV. With `towards` cells given, the search stops once
they are all settled; asking for another cell then completes the field.
"""
from __future__ import annotations

import numpy as np

from groundstation.planning import _search
from groundstation.planning.grid import PlanningError, PlanningGrid
from groundstation.planning.path import PlannedPath, SpeedsFn, cells_to_path


class DistanceField:
    """Shortest grid path lengths (metres) from every cell to `source`."""

    def __init__(self, grid: PlanningGrid, source, *, towards=None, towards_cells=None,
                 snap: float = 0.0, what: str = "source"):
        self.grid = grid
        self.source = np.asarray(source, float)
        self.snap = snap
        self.source_cell = grid.locate(self.source, what, snap)
        targets = np.empty(0, np.int64)
        if towards_cells is not None:
            targets = np.asarray(towards_cells, np.int64)
        elif towards is not None and len(towards):
            targets = self.cells_of(towards)
        self._run(targets[targets >= 0])

    def _run(self, targets: np.ndarray) -> None:
        g = self.grid
        self.dist, self.parent, self.settled = _search.dijkstra(
            g.moves, g.offs, g.costs, self.source_cell, targets)
        self.complete = len(targets) == 0

    def _cell(self, point) -> int:
        """Flat cell for a query point (snapped like the source); -1 if unusable."""
        try:
            return self.grid.locate(point, "point", max(self.snap, self.grid.inflation + self.grid.res))
        except PlanningError:
            return -1

    def _ensure(self, cells: np.ndarray) -> None:
        if not self.complete and not self.settled[cells[cells >= 0]].all():
            self._run(np.empty(0, np.int64))

    @property
    def goal_point(self) -> np.ndarray:
        """Where paths end: the source, or the free cell centre it was snapped to."""
        h = self.grid.horizontal(self.source)
        c = int(self.grid.flat_of_index(self.grid.arena.cell_of(h)))
        if c == self.source_cell and self.grid.point_clear(h[None])[0]:
            return self.source
        centre = self.grid.centres_of_flat(self.source_cell)
        return np.concatenate([centre, self.source[self.grid.dim:]])

    def cells_of(self, points) -> np.ndarray:
        """Flat cells of query points (snapped like `_cell`), -1 where unusable."""
        return self.grid.locate_many(np.atleast_2d(points), max(self.snap, self.grid.inflation + self.grid.res))

    def lengths(self, points, cells=None) -> np.ndarray:
        """Path length (m) from each point (n, dim|3) to the source; inf if unreachable.

        Grid distance of the point's cell plus the point's offset from that cell centre,
        so UAVs inside one cell are still ordered by how far they really are.
        """
        pts = np.atleast_2d(np.asarray(points, float))
        cells = self.cells_of(pts) if cells is None else np.asarray(cells, np.int64)
        self._ensure(cells)
        out = np.full(len(pts), np.inf)
        ok = cells >= 0
        if ok.any():
            h = self.grid.horizontal(pts[ok])
            off = np.linalg.norm(h - self.grid.centres_of_flat(cells[ok]), axis=1)
            out[ok] = self.dist[cells[ok]] + off
        return out

    def path_from(self, point, *, smooth: bool | None = None, speeds_fn: SpeedsFn | None = None,
                  end_height: float | None = None, cell: int | None = None) -> PlannedPath:
        """The shortest path from `point` to the source, read off the parent pointers.

        2-D arenas: `end_height` sets the height the path ends at (default: the source's).
        `cell`: the point's flat cell if already known (from `cells_of`).
        """
        cell = self._cell(point) if cell is None else int(cell)
        if cell < 0:
            self.grid.locate(point, "start", max(self.snap, self.grid.inflation + self.grid.res))
        self._ensure(np.array([cell]))
        if not np.isfinite(self.dist[cell]):
            raise PlanningError(f"no path from {_pt(point)} to {_pt(self.source)}: separated by obstacles")
        cells = _search.chain(self.parent, cell, self.source_cell)
        goal = self.goal_point
        if end_height is not None and self.grid.dim == 2:
            goal = np.array([goal[0], goal[1], end_height])
        return cells_to_path(self.grid, np.asarray(point, float), goal, cells,
                             float(self.dist[cell]), smooth, speeds_fn)


def _pt(p) -> str:
    return "(" + ", ".join(f"{float(v):.3f}" for v in np.ravel(p)) + ")"
