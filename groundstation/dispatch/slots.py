"""Where the m UAVs of one event hover: distinct slots around it, and paths ending there.

Flying drones cannot share a point, so the m UAVs of an event get slots at the safe
separation around the event (geometry.spread), each matched (Hungarian, straight line)
to the side its path arrives from; the distance-field path to the event centre is then
bent to end at the slot.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from groundstation.dispatch.geometry import SeparationConfig, bottleneck_assignment, spread
from groundstation.planning import PlannedPath, PlanningError, PlanningGrid, geometry, plan
from groundstation.planning.path import SpeedsFn


def event_slots(grid: PlanningGrid, sep: SeparationConfig, goal: np.ndarray, paths: list[PlannedPath],
                positions: np.ndarray, speeds: np.ndarray | None = None,
                etas: np.ndarray | None = None) -> list[np.ndarray]:
    """One slot (3,) per UAV (in the order of `paths`) around the event point `goal`.
    Without `speeds`: the slots nearest the sides the paths arrive from (shortest total
    straight-line assignment). With `speeds` and `etas` (each UAV's time to reach the event
    point along its path, waiting for its current work included): the slots and their
    assignment that let the last UAV arrive first (the event's waiting time), then the
    smallest total; each UAV's time to a slot is its time to the approach point (its path's
    last bend) plus the straight leg from there at its speed."""
    if len(paths) == 1:
        return [goal]
    approach = np.array([p.waypoints[-2] if len(p.waypoints) > 1 else q for p, q in zip(paths, positions)])
    if speeds is not None and etas is not None:
        s = np.asarray(speeds, float)
        lead = np.asarray(etas, float) - np.linalg.norm(approach[:, :2] - np.asarray(goal, float)[None, :2], axis=1) / s
        lead = np.maximum(lead, 0.0)
        pts = spread(goal, len(paths), grid, sep, towards=approach, speeds=s, lead=lead)
        T = lead[:, None] + np.linalg.norm(approach[:, None, :2] - pts[None, :, :2], axis=2) / s[:, None]
        r, c = bottleneck_assignment(T)
    else:
        pts = spread(goal, len(paths), grid, sep, towards=approach)
        d = np.linalg.norm(approach[:, None, :] - pts[None, :, :], axis=2)
        r, c = linear_sum_assignment(d)
    out: list[np.ndarray] = [goal] * len(paths)
    for i, j in zip(r, c):
        out[i] = pts[j]
    return out


def path_to_slot(grid: PlanningGrid, path: PlannedPath, start: np.ndarray, slot: np.ndarray, snap: float,
                 speeds_fn: SpeedsFn | None = None) -> PlannedPath:
    """`path` (to the event centre) ending at `slot` instead: its last point replaced by, or
    extended to, the slot when that segment is clear, else a new A* path (else `path`)."""
    w = path.waypoints
    if np.allclose(w[-1], slot):
        return path
    h_slot = np.ascontiguousarray(grid.horizontal(slot), dtype=float)
    clear = grid.point_clear(h_slot[None])[0] and grid.cell_free(h_slot[None])[0]

    def seg_ok(a):
        return geometry.segment_clear(np.ascontiguousarray(grid.horizontal(a), dtype=float), h_slot,
                                   grid.box_lo, grid.box_hi)
    if clear and len(w) >= 2 and seg_ok(w[-2]):
        new = np.vstack([w[:-1], slot[None]])
    elif clear and seg_ok(w[-1]):
        new = np.vstack([w, slot[None]])
    else:
        try:
            return plan(grid, start, slot, snap=snap, speeds_fn=speeds_fn)
        except PlanningError:
            return path
    if grid.dim == 2:   # the height ramp ends at the slot's height
        new[-1, 2] = slot[2]
    length = float(np.linalg.norm(np.diff(new, axis=0), axis=1).sum())
    speeds = None if speeds_fn is None else np.asarray(speeds_fn(new), float)
    return PlannedPath(new, length, path.grid_length, speeds)
