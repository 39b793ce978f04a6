"""Landing-spot clearance: the nearest point on the floor clear of drones lying there.

A drone in `emergency` (motors stopped, a wreck on the floor) or landed and idle occupies its
last known floor position; a failsafe that lands a drone picks the free point nearest its
candidate spot, at least `clearance` (the fleet's separation distance) from every occupant.
Every failsafe that lands a drone (battery, mocap loss, link loss) uses `clear_spot`.
"""
from __future__ import annotations

import numpy as np

from groundstation.loop.fleet import Fleet
from groundstation.loop.statemachine import AIRBORNE


def free_landing_spot(candidate_xy, occupied_xy, clearance: float, arena, ring_step: float = 0.1,
                      max_rings: int = 40, samples: int = 24) -> np.ndarray:
    """Nearest point (2,) to `candidate_xy` inside `arena`, outside obstacles, >= `clearance` from
    every row of `occupied_xy` (m, 2); the candidate itself if already free (or nothing is free)."""
    c = np.asarray(candidate_xy, dtype=float)[:2]
    occ = np.asarray(occupied_xy, dtype=float).reshape(-1, 2)
    r = ring_step * np.arange(1, max_rings + 1)
    ang = np.linspace(0.0, 2 * np.pi, samples, endpoint=False)
    ring = c + np.stack([np.outer(r, np.cos(ang)), np.outer(r, np.sin(ang))], axis=-1).reshape(-1, 2)
    pts = np.vstack([c[None], ring])  # ordered by distance to the candidate
    ok = np.ones(len(pts), dtype=bool)
    if len(occ):
        ok &= np.linalg.norm(pts[:, None] - occ[None], axis=-1).min(axis=1) >= clearance
    size = np.asarray(arena.size, dtype=float)[:2]
    ok &= np.all((pts >= 0.0) & (pts <= size), axis=1)
    if ok.any():
        q = pts[ok] if arena.dim == 2 else np.column_stack((pts[ok], np.full(int(ok.sum()), 0.05)))
        ok[ok] &= ~np.asarray(arena.in_obstacle(q), dtype=bool)
    return pts[np.argmax(ok)] if ok.any() else c


def floor_occupants(fleet: Fleet, skip: int) -> np.ndarray:
    """(m, 2) floor positions of drones on the ground (emergency or idle), drone `skip` excluded."""
    idx = [j for j, s in enumerate(fleet.states) if j != skip and s not in AIRBORNE]
    return np.array([fleet.position(j)[:2] for j in idx], dtype=float).reshape(-1, 2)


def airborne_spots(fleet: Fleet, skip: int) -> np.ndarray:
    """(m, 2) where the other airborne drones are and where they are going (positions and targets)."""
    idx = [j for j, s in enumerate(fleet.states) if j != skip and s in AIRBORNE]
    pts = [fleet.position(j)[:2] for j in idx] + [np.asarray(fleet.targets[j][:2], dtype=float) for j in idx]
    return np.array(pts, dtype=float).reshape(-1, 2)


def clear_spot(fleet: Fleet, i: int, xy) -> np.ndarray:
    """`xy` (2,) moved to the nearest point >= the fleet's separation distance from every
    drone on the floor (drone i excluded), inside the arena and outside obstacles; where one
    exists, also that far from the other airborne drones and their targets (so the drone can
    get there: avoidance keeps flying drones apart)."""
    clearance = fleet.cfg.separation
    floor = floor_occupants(fleet, i)
    c = np.asarray(xy, dtype=float)[:2]
    both = free_landing_spot(c, np.vstack([floor, airborne_spots(fleet, i)]), clearance, fleet.cfg.arena)
    if len(floor) == 0 or np.linalg.norm(floor - both, axis=1).min() >= clearance:
        return both
    return free_landing_spot(c, floor, clearance, fleet.cfg.arena)


def floor_free_below(fleet: Fleet, i: int, xy) -> bool:
    """True if drone i may land straight down at `xy`: no drone on the floor within the
    fleet's separation distance (airborne drones do not count: avoidance handles them)."""
    clearance = fleet.cfg.separation
    floor = floor_occupants(fleet, i)
    xy = np.asarray(xy, dtype=float)[:2]
    return not len(floor) or bool(np.linalg.norm(floor - xy, axis=1).min() >= clearance)
