"""Landing spots the planner accepts, clear of drones lying on the floor.

A drone in `emergency` (motors stopped, a wreck on the floor) or landed and idle occupies its
last known floor position; a failsafe that lands a drone picks the free point nearest its
candidate spot that is
- at least `clearance` (the fleet's separation distance) from every occupant,
- inside the walls by the planner's `wall_clearance` and outside every obstacle grown by the
  planner's clearance (`LoopConfig.wall_clearance`, `obstacle_clearance`), so the planner and
  the geofence accept a path there (a spot the planner refuses made the failsafe land in
  place, onto the drone below),
- and reachable: the fleet's planner finds a path to it at the flight height and the fleet's
  path checks (the geofence) accept that path.
`clear_spot` returns None when no such spot is found: the failsafe then holds the drone and
its alert says so, instead of landing on another drone. Every failsafe that lands a drone
(battery, mocap loss, link loss) uses `clear_spot`, and so does the station that lands
everyone at its shutdown (`land_clear`).
"""
from __future__ import annotations

import logging
from itertools import chain
from typing import Iterator

import numpy as np

from groundstation.core.errors import UserError
from groundstation.loop.fleet import Fleet
from groundstation.loop.statemachine import AIRBORNE, State

log = logging.getLogger(__name__)

MAX_PLANS = 16  # candidate spots tried with the planner per choice (nearest first)
MIN_FLIGHT_HEIGHT = 0.3  # m: the failsafes fly to a landing spot at least this high


RING_CHUNKS = (0, 2, 8)  # rings evaluated together (0: the candidate itself): most spots are found early


def candidate_chunks(candidate_xy, occupied_xy, clearance: float, arena, ring_step: float = 0.1,
                     max_rings: int = 40, samples: int = 24, wall_clearance: float = 0.0,
                     obstacle_clearance: float = 0.0) -> Iterator[np.ndarray]:
    """`landing_candidates` in the same order, a few rings at a time (points (k, 2) per chunk): a
    caller that stops at the first acceptable point rarely pays for the outer rings (all 40 rings
    against 19 other drones took ~2 ms, the largest part of a failsafe's landing choice)."""
    c = np.asarray(candidate_xy, dtype=float)[:2]
    occ = np.asarray(occupied_xy, dtype=float).reshape(-1, 2)
    ang = np.linspace(0.0, 2 * np.pi, samples, endpoint=False)
    unit = np.column_stack((np.cos(ang), np.sin(ang)))
    size = np.asarray(arena.size, dtype=float)[:2]
    bounds = [b for b in RING_CHUNKS if b < max_rings] + [max_rings]
    for lo, hi in zip([-1] + bounds[:-1], bounds):  # rings lo+1..hi (ring 0: the candidate)
        rings = np.arange(max(lo + 1, 1), hi + 1)
        pts = (c + ring_step * rings[:, None, None] * unit[None]).reshape(-1, 2)
        if lo < 0:  # ring 0: the candidate itself, first
            pts = np.vstack([c[None], pts])
        ok = np.all((pts >= wall_clearance - 1e-9) & (pts <= size - wall_clearance + 1e-9), axis=1)
        if len(occ) and ok.any():
            d2 = ((pts[ok, None, :] - occ[None]) ** 2).sum(axis=-1).min(axis=1)
            ok[ok] = d2 >= clearance * clearance
        if ok.any() and len(arena.obstacles):
            q = pts[ok] if arena.dim == 2 else np.column_stack((pts[ok], np.full(int(ok.sum()), 0.05)))
            ok[ok] &= ~np.asarray(arena.in_obstacle(q, obstacle_clearance), dtype=bool)
        if ok.any():
            yield pts[ok]


def landing_candidates(candidate_xy, occupied_xy, clearance: float, arena, ring_step: float = 0.1,
                       max_rings: int = 40, samples: int = 24, wall_clearance: float = 0.0,
                       obstacle_clearance: float = 0.0) -> np.ndarray:
    """Points (k, 2), nearest to `candidate_xy` first (the candidate itself, then rings around it),
    that lie at least `wall_clearance` inside the arena, outside every obstacle grown by
    `obstacle_clearance`, and at least `clearance` from every row of `occupied_xy` (m, 2)."""
    chunks = list(candidate_chunks(candidate_xy, occupied_xy, clearance, arena, ring_step, max_rings, samples,
                                   wall_clearance, obstacle_clearance))
    return np.vstack(chunks) if chunks else np.empty((0, 2))


def free_landing_spot(candidate_xy, occupied_xy, clearance: float, arena, ring_step: float = 0.1,
                      max_rings: int = 40, samples: int = 24, wall_clearance: float = 0.0,
                      obstacle_clearance: float = 0.0) -> np.ndarray | None:
    """Nearest point (2,) to `candidate_xy` of `landing_candidates` (the candidate itself if it is
    free), None when no point within `max_rings * ring_step` qualifies."""
    pts = landing_candidates(candidate_xy, occupied_xy, clearance, arena, ring_step, max_rings, samples,
                             wall_clearance, obstacle_clearance)
    return pts[0].copy() if len(pts) else None


def floor_occupants(fleet: Fleet, skip: int) -> np.ndarray:
    """(m, 2) floor positions of drones on the ground (emergency or idle) and of those landing
    (where they will be: their landing target), drone `skip` excluded. A drone landing below
    another is on the floor by the time the other comes down: the soak's collision at the
    station's shutdown, cf2 landing straight down onto cf9 that had landed under it."""
    pts = [fleet.position(j)[:2] if s not in AIRBORNE else np.asarray(fleet.targets[j][:2], dtype=float)
           for j, s in enumerate(fleet.states) if j != skip and (s not in AIRBORNE or s == State.LANDING)]
    return np.array(pts, dtype=float).reshape(-1, 2)


def airborne_spots(fleet: Fleet, skip: int) -> np.ndarray:
    """(m, 2) where the other airborne drones are and where they are going (positions and targets)."""
    idx = [j for j, s in enumerate(fleet.states) if j != skip and s in AIRBORNE]
    pts = [fleet.position(j)[:2] for j in idx] + [np.asarray(fleet.targets[j][:2], dtype=float) for j in idx]
    return np.array(pts, dtype=float).reshape(-1, 2)


def reachable(fleet: Fleet, i: int, goal: np.ndarray, source: str, floor: np.ndarray, clearance: float) -> bool:
    """True when the fleet's planner finds a path for drone i to `goal` (3,), the fleet's path
    checks accept it, and the path's end (the planner may move a goal to a grid cell) still
    stands `clearance` (less one grid cell) from every drone on the floor."""
    try:
        wps = np.asarray(fleet.planner(fleet.position(i), goal), dtype=float)
    except (UserError, ValueError):
        return False
    if wps.ndim != 2 or len(wps) < 2 or fleet.path_refused(i, wps, "landing", source):
        return False
    slack = float(fleet.cfg.arena.resolution)
    return not len(floor) or bool(np.linalg.norm(floor - wps[-1, :2], axis=1).min() >= clearance - slack)


def clear_spot(fleet: Fleet, i: int, xy, source: str = "", height: float | None = None,
               margin: float = 0.0) -> np.ndarray | None:
    """`xy` (2,) moved to the nearest spot drone i can land on: >= the fleet's separation distance
    from every drone on the floor (drone i excluded), inside the walls and outside obstacles by
    the planner's clearances, with a path there at `height` (default: the drone's, at least
    0.3 m) that the planner finds and the fleet's path checks accept; where one exists, also
    that far from the other airborne drones and their targets; `margin` m more for a drone
    whose position is uncertain (dead-reckoned). None: no such spot."""
    cfg = fleet.cfg
    clearance = cfg.separation + margin
    floor = floor_occupants(fleet, i)
    c = np.asarray(xy, dtype=float)[:2]
    z = max(float(fleet.position(i)[2]) if height is None else float(height), MIN_FLIGHT_HEIGHT)
    walls, grown = getattr(cfg, "wall_clearance", 0.0), getattr(cfg, "obstacle_clearance", 0.0)
    tried: set[tuple[float, float]] = set()
    for occupied in (np.vstack([floor, airborne_spots(fleet, i)]), floor):
        plans = 0
        chunks = candidate_chunks(c, occupied, clearance, cfg.arena, wall_clearance=walls, obstacle_clearance=grown)
        for p in chain.from_iterable(chunks):  # nearest first, the outer rings only if it gets there
            key = (round(float(p[0]), 6), round(float(p[1]), 6))
            if key in tried:
                continue
            tried.add(key)
            if reachable(fleet, i, np.array([p[0], p[1], z]), source, floor, clearance):
                return p.copy()
            plans += 1
            if plans >= MAX_PLANS:
                break
    return None


def floor_free_below(fleet: Fleet, i: int, xy, margin: float = 0.0) -> bool:
    """True if drone i may land straight down at `xy`: no drone on the floor within the
    fleet's separation distance plus `margin` (airborne drones do not count: avoidance handles them)."""
    clearance = fleet.cfg.separation + margin
    floor = floor_occupants(fleet, i)
    xy = np.asarray(xy, dtype=float)[:2]
    return not len(floor) or bool(np.linalg.norm(floor - xy, axis=1).min() >= clearance)


def land_clear(fleet: Fleet, i: int, source: str = "operator") -> str:
    """Land drone i (taking off, hovering or flying) clear of the drones on the floor: straight
    down when the floor below is free (`floor_free_below`), else first at its height (at least
    0.3 m) to the nearest spot `clear_spot` finds, then down there. Only when no such spot is
    reachable does it land straight down anyway (what a station that lands everyone must still
    do). The fleet's reply message; UserError if `source` may not command the drone."""
    refusal = fleet.authority.refusal(i, source)
    if refusal is not None:
        raise UserError(str(refusal))
    p = fleet.position(i)
    if not floor_free_below(fleet, i, p[:2]):
        xy = clear_spot(fleet, i, p[:2], source)
        if xy is not None:
            try:
                return fleet.land(i, source=source, at=[xy[0], xy[1], max(float(p[2]), MIN_FLIGHT_HEIGHT)]).message
            except (UserError, ValueError) as exc:
                log.warning("%s: landing clear of the floor refused (%s): landing where it is", fleet.names[i], exc)
        else:
            log.warning("%s: no landing spot clear of the drones on the floor is reachable: landing where it is",
                        fleet.names[i])
    return fleet.land(i, source=source).message
