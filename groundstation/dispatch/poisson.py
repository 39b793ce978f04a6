"""Poisson event stream whose positions follow the scenario's densities (for experiments).

Arrivals form a homogeneous Poisson process of `rate` events per second (exponential
gaps); each event's class c is drawn with probability w_c = rate_c / sum(rates) (the
scenario's relative rates), and its position from phi_c: a free grid cell drawn with the
class' cell masses (FORMAT.md: uniform over free space, or a gaussian truncated to free
space) and a uniform point inside that cell outside every obstacle. Deterministic for a
seed (numpy default_rng).
"""
from __future__ import annotations

from dataclasses import dataclass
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


@dataclass(frozen=True)
class EventStream:
    """A drawn Poisson stream whose `Event`s are made when asked for: event i arrives `offsets[i]`
    s after the stream starts (a mission draws its stream before flight and makes each event as
    it arrives: 300 events took ~8 ms to make, 10,000 ~0.25 s, too long for one control tick)."""

    offsets: np.ndarray  # (k,) s after the start, increasing
    m: np.ndarray  # (k,) UAVs needed
    positions: np.ndarray  # (k, dim) m
    service: np.ndarray  # (k,) s
    id_prefix: str = "p"

    def __len__(self) -> int:
        return len(self.offsets)

    def event(self, i: int, start: float) -> Event:
        """Event i of a stream started at `start` (its id: the prefix and i + 1)."""
        return Event(id=f"{self.id_prefix}{i + 1}", position=tuple(float(v) for v in self.positions[i]),
                     m=int(self.m[i]), service_time=float(self.service[i]), arrival_time=float(start + self.offsets[i]))

    def events(self, start: float) -> list[Event]:
        return [self.event(i, start) for i in range(len(self))]


def poisson_stream(arena: Arena, classes: Sequence, rate: float, *, seed: int,
                   count: int | None = None, horizon: float | None = None,
                   service_time: float = 5.0, service: Literal["fixed", "exponential"] = "fixed",
                   id_prefix: str = "p") -> EventStream:
    """A Poisson stream: `count` events, or all arriving within `horizon` s of its start.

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
        offsets = np.cumsum(rng.exponential(1.0 / rate, n))
        offsets = offsets[offsets < horizon]
    else:
        offsets = np.cumsum(rng.exponential(1.0 / rate, count))
    w = np.array([c.rate for c in classes], float)
    kinds = rng.choice(len(classes), size=len(offsets), p=w / w.sum())
    pos = np.empty((len(offsets), arena.dim))
    for k, c in enumerate(classes):
        sel = kinds == k
        if sel.any():
            pos[sel] = sample_positions(arena, c, int(sel.sum()), rng)
    if service == "exponential":
        serv = rng.exponential(service_time, len(offsets))
    elif service == "fixed":
        serv = np.full(len(offsets), float(service_time))
    else:
        raise ValueError(f"service: must be 'fixed' or 'exponential', got {service!r}")
    m = np.array([int(c.m) for c in classes], dtype=np.int64)[kinds]
    return EventStream(offsets=offsets, m=m, positions=pos, service=serv, id_prefix=id_prefix)


def poisson_events(arena: Arena, classes: Sequence, rate: float, *, seed: int,
                   count: int | None = None, horizon: float | None = None, start: float = 0.0,
                   service_time: float = 5.0, service: Literal["fixed", "exponential"] = "fixed",
                   id_prefix: str = "p") -> list[Event]:
    """Events of a Poisson stream (`poisson_stream`) started at `start`."""
    return poisson_stream(arena, classes, rate, seed=seed, count=count, horizon=horizon, service_time=service_time,
                          service=service, id_prefix=id_prefix).events(start)
