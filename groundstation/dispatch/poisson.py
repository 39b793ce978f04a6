"""Poisson event stream whose positions follow the scenario's densities (for experiments).

Arrivals form a homogeneous Poisson process of `rate` events per second (exponential
gaps); each event's class c is drawn with probability w_c = rate_c / sum(rates) (the
scenario's relative rates), and its position from phi_c: a free grid cell drawn with the
class' cell masses (FORMAT.md: uniform over free space, or a gaussian truncated to free
space) and a uniform point inside that cell outside every obstacle. Deterministic for a
seed (numpy default_rng).
"""
from __future__ import annotations

from typing import Literal, Sequence

import numpy as np

from groundstation.core.arena import Arena
from groundstation.coverage.density import class_mass
from groundstation.dispatch.events import Event


def sample_positions(arena: Arena, event_class, count: int, rng: np.random.Generator) -> np.ndarray:
    """`count` points (count, dim) distributed with the class' density over free space."""
    free = arena.free_mask.ravel()
    centres = arena.centres[free]
    mass = class_mass(centres, event_class)
    cells = rng.choice(len(centres), size=count, p=mass)
    pts = centres[cells] + rng.uniform(-0.5, 0.5, (count, arena.dim)) * arena.resolution
    for _ in range(50):   # redraw the offsets of points that fell into an obstacle's edge
        bad = arena.in_obstacle(pts) | ~arena.inside(pts)
        if not bad.any():
            break
        pts[bad] = centres[cells[bad]] + rng.uniform(-0.5, 0.5, (int(bad.sum()), arena.dim)) * arena.resolution
    bad = arena.in_obstacle(pts) | ~arena.inside(pts)
    pts[bad] = centres[cells[bad]]
    return pts


def poisson_events(arena: Arena, classes: Sequence, rate: float, *, seed: int,
                   count: int | None = None, horizon: float | None = None, start: float = 0.0,
                   service_time: float = 5.0, service: Literal["fixed", "exponential"] = "fixed",
                   id_prefix: str = "p") -> list[Event]:
    """Events of a Poisson stream: `count` of them, or all arriving before `start + horizon`.

    `classes`: objects with `m`, `rate`, `density`, `mean`, `sigma` (the scenario's
    `[[events]]` tables). `service_time` is the fixed time, or the mean of an exponential.
    """
    if not rate > 0 or not np.isfinite(rate):
        raise ValueError("rate: must be a positive number of events per second")
    if (count is None) == (horizon is None):
        raise ValueError("give exactly one of count and horizon")
    if not classes:
        raise ValueError("classes: need at least one event class")
    rng = np.random.default_rng(seed)
    if count is None:
        assert horizon is not None  # exactly one of count and horizon (checked above)
        # enough gaps for the horizon with overwhelming probability, then cut
        n = int(rate * horizon + 10 * np.sqrt(rate * horizon + 1) + 10)
        times = start + np.cumsum(rng.exponential(1.0 / rate, n))
        times = times[times < start + horizon]
    else:
        times = start + np.cumsum(rng.exponential(1.0 / rate, count))
    w = np.array([c.rate for c in classes], float)
    kinds = rng.choice(len(classes), size=len(times), p=w / w.sum())
    pos = np.empty((len(times), arena.dim))
    for k, c in enumerate(classes):
        sel = kinds == k
        if sel.any():
            pos[sel] = sample_positions(arena, c, int(sel.sum()), rng)
    if service == "exponential":
        serv = rng.exponential(service_time, len(times))
    elif service == "fixed":
        serv = np.full(len(times), float(service_time))
    else:
        raise ValueError(f"service: must be 'fixed' or 'exponential', got {service!r}")
    return [Event(id=f"{id_prefix}{i + 1}", position=tuple(float(v) for v in pos[i]), m=int(classes[kinds[i]].m),
                  service_time=float(serv[i]), arrival_time=float(times[i])) for i in range(len(times))]
