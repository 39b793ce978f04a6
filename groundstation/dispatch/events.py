"""Events (report sections I-A, II): where, how many UAVs (m), how long, when; and status.

An `Event` is an immutable snapshot; the dispatcher replaces it at every status change
(queued -> assigned -> in_service -> done, or failed with a reason) and reports each
new snapshot so the station can publish it. `validate_event` turns outside input (bus,
CLI, generator) into a checked Event or raises `EventError` with a one-line message.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from enum import Enum

import numpy as np

from groundstation.core.arena import Arena
from groundstation.core.errors import UserError

MAX_SERVICE_TIME = 3600.0  # s: an event keeps its UAVs at most this long (longer ones would tie up the fleet)


class EventError(UserError):
    """An event that cannot be accepted (bad position, m, times or id)."""


class EventState(str, Enum):
    QUEUED = "queued"          # waiting for m UAVs
    ASSIGNED = "assigned"      # m UAVs chosen and en route (or reserved)
    IN_SERVICE = "in_service"  # all m arrived; service clock running
    DONE = "done"              # service time elapsed; UAVs released
    FAILED = "failed"          # cannot be or stopped being served; see `reason`


FINAL = (EventState.DONE, EventState.FAILED)


@dataclass(frozen=True)
class Event:
    """One event. Position in metres (arena dim, or 3 with z for 2-D arenas), times in s."""

    id: str
    position: tuple[float, ...]
    m: int = 1
    service_time: float = 5.0
    arrival_time: float = 0.0
    status: EventState = EventState.QUEUED
    uavs: tuple[int, ...] = ()
    assigned_time: float | None = None
    service_start: float | None = None
    end_time: float | None = None
    reason: str = ""

    @property
    def waiting_time(self) -> float | None:
        """Arrival to the moment the m-th UAV arrived (the report's cost), s."""
        return None if self.service_start is None else self.service_start - self.arrival_time

    def with_status(self, status: EventState, **changes) -> "Event":
        return replace(self, status=status, **changes)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["status"] = self.status.value
        d["position"] = list(self.position)
        d["uavs"] = list(self.uavs)
        d["waiting_time"] = self.waiting_time
        return d


def _num(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise EventError(f"event {what}: expected a number, got {_plain(value)}")
    v = float(value)
    if not math.isfinite(v):
        raise EventError(f"event {what}: must be a finite number, got {v}")
    return v


def _plain(value) -> str:
    """An outside value in a message as Python writes it (numpy scalars as numbers), cut short."""
    text = repr(value.tolist() if hasattr(value, "tolist") else value)
    return text if len(text) <= 40 else text[:37] + "..."


def _point(p: np.ndarray) -> str:
    return "(" + ", ".join(f"{float(v):g}" for v in np.round(p, 3)) + ")"


def validate_event(event: Event, arena: Arena, n_uavs: int) -> Event:
    """Check an event against the arena and fleet size; return it with clean types.

    Errors (EventError, one line): empty id; position not `dim` (or 3 for a 2-D arena)
    finite numbers; outside the arena; inside an obstacle; m not an integer in 1..n_uavs;
    service_time not within 0..MAX_SERVICE_TIME s (3600); arrival_time not finite.
    """
    if not isinstance(event.id, str) or not event.id.strip():
        raise EventError(f"event id: must be a non-empty string, got {_plain(event.id)}")
    eid = event.id
    try:
        pos = list(event.position)
    except TypeError:
        raise EventError(f"event {eid}: position: expected a list of numbers, got {_plain(event.position)}") from None
    dims = (arena.dim,) if arena.dim != 2 else (2, 3)
    if len(pos) not in dims:
        want = " or ".join(str(d) for d in dims)
        raise EventError(f"event {eid}: position: expected {want} coordinates, got {len(pos)}")
    p = np.array([_num(v, f"{eid} position[{i}]") for i, v in enumerate(pos)])
    h = p[: arena.dim]
    size = np.asarray(arena.size, float)
    if np.any(h < 0) or np.any(h > size):
        box = " x ".join(f"[0, {s:g}]" for s in arena.size)
        raise EventError(f"event {eid}: position {_point(h)} is outside the arena {box} m")
    if arena.in_obstacle(h[None])[0]:
        raise EventError(f"event {eid}: position {_point(h)} is inside an obstacle")
    if isinstance(event.m, bool) or not isinstance(event.m, (int, np.integer)):
        raise EventError(f"event {eid}: m: expected an integer, got {_plain(event.m)}")
    if not 1 <= int(event.m) <= n_uavs:
        raise EventError(f"event {eid}: m = {event.m} is out of range: the fleet has {n_uavs} UAVs (need 1..{n_uavs})")
    service = _num(event.service_time, f"{eid} service_time")
    if not 0 <= service <= MAX_SERVICE_TIME:
        raise EventError(f"event {eid}: service_time must be within 0..{MAX_SERVICE_TIME:g} s, got {service:g}")
    arrival = _num(event.arrival_time, f"{eid} arrival_time")
    return replace(event, position=tuple(float(v) for v in p), m=int(event.m),
                   service_time=service, arrival_time=arrival)
