"""Path planning on the arena grid (report section IV-B, Appendix C-C).

- `PlanningGrid(arena, PlannerConfig)`: obstacles inflated by drone radius + margin.
- `plan(grid, start, goal)`: A* (8-connected 2-D / 26-connected 3-D), line-of-sight
  smoothing, waypoints (k, 3) in metres, optional `speeds_fn` velocity profile.
- `DistanceField(grid, source)`: one Dijkstra search giving every cell's path length
  to `source` and the path from any point, for dispatch and re-coverage.
"""
from groundstation.planning.field import DistanceField
from groundstation.planning.grid import PlannerConfig, PlanningError, PlanningGrid
from groundstation.planning.path import PlannedPath, path_clear, plan, polyline_length, shortest_cells, warm_up

__all__ = ["DistanceField", "PlannerConfig", "PlanningError", "PlanningGrid", "PlannedPath",
           "path_clear", "plan", "polyline_length", "shortest_cells", "warm_up"]
