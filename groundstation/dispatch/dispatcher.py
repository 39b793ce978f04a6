"""First-come-first-served event handling (report sections I-A, II, V-D; Fig. 1, Fig. 17).

`Dispatcher` is a pure, clock-free state object: time, UAV positions and which UAVs are
flying and healthy are passed in; it returns actions (`GoTo` paths, `StatusChange`
snapshots to publish, `Notice`s). For each event, ONE distance field from the event gives
every UAV's path length; the m free UAVs with the shortest travel times go (ties prefer
non-crossing paths, selection.py). m UAVs cannot share a point, so they are given slots
around the event at the safe separation (geometry.spread).

Queue policy: strict FCFS, as in the report: an event that cannot get m UAVs waits and
so do all later ones (no overtaking), so a big event is never starved by small ones.
`allow_overtake=True` lets later events that can be served now go first.
Option `use_busy` (the report's recommendation VIII): a UAV in service, whose free time is
known (service start + service time), is a candidate with travel time = time until free
+ path length / speed; if chosen it is reserved and flies to the new event when done.

Lifecycle: queued -> assigned (UAVs en route) -> in_service (all m arrived; waiting time
= service start - arrival) -> done after the service time (UAVs free again). A UAV taken
away (no longer available: a failsafe or the operator holds it, or it is lost) puts its
event back at the front of the queue, its other UAVs free, to be reassigned in the same
tick (after `max_requeues` times it fails). Failed with a reason if the event is
cancelled, its path is refused by the loop, or fewer than m UAVs can reach it at all.
When the set of free UAVs changes and a `coverage` callable is given, the free UAVs
are re-assigned to the optimal configuration (recoverage.py); with `home` points instead
(baselines: parked at the start, a fixed grid), each UAV that becomes free flies back to
its own home point.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Literal

import numpy as np

from groundstation.dispatch.events import FINAL, Event, EventError, EventState, validate_event
from groundstation.dispatch.geometry import SeparationConfig, to3
from groundstation.dispatch.recoverage import CoverageFn, recover
from groundstation.dispatch.selection import choose
from groundstation.dispatch.slots import event_slots, path_to_slot
from groundstation.planning import DistanceField, PlannedPath, PlanningError, PlanningGrid, plan
from groundstation.planning.path import SpeedsFn


@dataclass(frozen=True)
class DispatchConfig:
    """Dispatch settings (s, m)."""

    tie_tolerance: float = 0.05      # s: travel times this close to the m-th count as tied
    arrive_tolerance: float = 0.15   # m: a UAV this close to its slot has arrived
    use_busy: bool = False           # recommendation VIII: consider UAVs that will be free sooner
    allow_overtake: bool = False     # FCFS by default: no later event overtakes a waiting one
    snap: float | None = None        # m: serve points this close to a free cell; default inflation + 1 cell
    max_tie_combinations: int = 256
    max_requeues: int = 8            # UAVs taken away from one event before it fails
    separation: SeparationConfig = field(default_factory=SeparationConfig)

    def validate(self) -> None:
        if self.tie_tolerance < 0:
            raise ValueError("tie_tolerance: must be >= 0")
        if not self.arrive_tolerance > 0:
            raise ValueError("arrive_tolerance: must be positive")
        if not 0 <= self.max_requeues <= 100:
            raise ValueError(f"max_requeues: must be within 0..100, got {self.max_requeues}")
        self.separation.validate()


@dataclass(frozen=True)
class GoTo:
    """Fly `uav` along `path` (for an event, or to a coverage position)."""

    uav: int
    path: PlannedPath
    purpose: Literal["event", "coverage"]
    event_id: str | None = None


@dataclass(frozen=True)
class StatusChange:
    """The new snapshot of an event whose status changed (publish it)."""

    event: Event


@dataclass(frozen=True)
class Notice:
    """Something the operator should see (e.g. a re-coverage that could not be planned)."""

    text: str


Action = GoTo | StatusChange | Notice


class Dispatcher:
    """Event queue and assignment state for a fleet of `len(speeds)` UAVs on `grid`."""

    def __init__(self, grid: PlanningGrid, speeds, config: DispatchConfig | None = None,
                 coverage: CoverageFn | None = None, speeds_fn: SpeedsFn | None = None,
                 home=None, coverage_cost: Callable[[np.ndarray, np.ndarray], float] | None = None):
        self.grid = grid
        self.speeds = np.asarray(speeds, float).reshape(-1)
        self.n = len(self.speeds)
        self.config = config or DispatchConfig()
        self.config.validate()
        self.coverage = coverage
        self.coverage_cost = coverage_cost    # (points (k, dim), speeds (k,)) -> J, to price separations
        if coverage is not None and home is not None:
            raise ValueError("give either coverage or home, not both")
        self.home = None if home is None else to3(grid, home)
        if self.home is not None and len(self.home) != self.n:
            raise ValueError(f"home: need {self.n} points")
        self.speeds_fn = speeds_fn
        self.snap = grid.inflation + grid.res if self.config.snap is None else self.config.snap
        self._events: dict[str, Event] = {}
        self._queue: list[str] = []
        self._busy: dict[int, str] = {}       # uav -> event it is flying to or serving
        self._reserved: dict[int, str] = {}   # uav -> next event (use_busy)
        self._slot: dict[int, np.ndarray] = {}
        self._next_slot: dict[int, np.ndarray] = {}
        self._arrived: dict[str, set[int]] = {}
        self._in_service: dict[str, None] = {}    # ordered set of events in service
        self._moving: dict[int, np.ndarray] = {}   # active path waypoints, for crossing checks
        self._free_key: tuple[int, ...] | None = None
        self._out: list[Action] = []
        self._count = 0
        self._requeues: dict[str, int] = {}   # event -> times its UAVs were taken away
        # (t, total path length, change by separating coincident points, change of coverage cost or None)
        self.recoverage_log: list[tuple[float, float, float, float | None]] = []

    # ---- queries -------------------------------------------------------------------------
    @property
    def events(self) -> dict[str, Event]:
        return dict(self._events)

    @property
    def queue(self) -> list[str]:
        return list(self._queue)

    def event(self, event_id: str) -> Event:
        return self._events[event_id]

    def task_of(self, uav: int) -> str | None:
        """Event id the UAV is flying to or serving, None when free."""
        return self._busy.get(uav)

    def free_uavs(self, available) -> list[int]:
        avail = np.asarray(available, bool)
        return [u for u in range(self.n) if avail[u] and u not in self._busy and u not in self._reserved]

    def next_id(self) -> str:
        while True:
            self._count += 1
            eid = f"e{self._count}"
            if eid not in self._events:
                return eid

    # ---- inputs --------------------------------------------------------------------------
    def submit(self, event: Event) -> str:
        """Validate and queue an event (EventError with a one-line reason). Returns its id."""
        ev = validate_event(event, self.grid.arena, self.n)
        if ev.id in self._events:
            raise EventError(f"event {ev.id}: id already used")
        try:
            self.grid.locate(ev.position, f"event {ev.id}", self.snap)
        except PlanningError as exc:
            raise EventError(f"event {ev.id}: cannot be served safely: {exc}") from None
        ev = ev.with_status(EventState.QUEUED, uavs=(), reason="")
        self._events[ev.id] = ev
        self._queue.append(ev.id)
        self._out.append(StatusChange(ev))
        return ev.id

    def fail(self, event_id: str, reason: str, t: float) -> None:
        """Stop an event (cancel, or lost UAV): its UAVs become free."""
        ev = self._events[event_id]
        if ev.status in FINAL:
            return
        if event_id in self._queue:
            self._queue.remove(event_id)
        self._in_service.pop(event_id, None)
        self._release(ev, t)
        self._set(ev.with_status(EventState.FAILED, end_time=t, reason=reason))

    def refuse(self, uav: int, reason: str, t: float) -> None:
        """The loop refused the path given to `uav` (e.g. it leaves the geofence): its event,
        if it has one, fails with `reason` (the same path would be refused again); a coverage
        move is dropped and the UAV stays where it is."""
        self._moving.pop(uav, None)
        eid = self._busy.get(uav) or self._reserved.get(uav)
        if eid is not None:
            self.fail(eid, f"UAV {uav}'s path refused: {reason}", t)

    def requeue(self, event_id: str, reason: str, t: float) -> None:
        """Put an assigned or in-service event back at the front of the queue (a UAV of it was
        taken away); its other UAVs are free again. After `max_requeues` it fails instead."""
        ev = self._events[event_id]
        if ev.status in FINAL:
            return
        n = self._requeues.get(event_id, 0) + 1
        self._requeues[event_id] = n
        if n > self.config.max_requeues:
            self.fail(event_id, f"{reason} ({n - 1} times already)", t)
            return
        self._in_service.pop(event_id, None)
        self._release(ev, t)
        if event_id in self._queue:
            self._queue.remove(event_id)
        self._queue.insert(0, event_id)
        self._set(ev.with_status(EventState.QUEUED, uavs=(), assigned_time=None, service_start=None,
                                 reason=f"requeued: {reason}"))

    def on_uav_arrived(self, uav: int, t: float) -> None:
        """The UAV reached its slot at its current event (also detected from positions)."""
        eid = self._busy.get(uav)
        if eid is None or self._events[eid].status != EventState.ASSIGNED:
            return
        self._arrived[eid].add(uav)
        self._moving.pop(uav, None)
        ev = self._events[eid]
        if len(self._arrived[eid]) == ev.m:
            self._set(ev.with_status(EventState.IN_SERVICE, service_start=t))
            self._in_service[eid] = None

    def tick(self, t: float, positions, available) -> list[Action]:
        """Advance the event handling to time `t`; returns the actions to carry out.

        `positions` (n, 2|3): UAV positions; `available` (n,) bool: UAVs flying and healthy
        (the dispatcher itself knows which of them are busy).
        """
        pos = to3(self.grid, positions)
        avail = np.asarray(available, bool).reshape(-1)
        if len(pos) != self.n or len(avail) != self.n:
            raise ValueError(f"tick: need {self.n} positions and availability flags")
        self._lost(avail, t)
        self._arrivals(pos, t)
        self._finish(pos, t)
        self._dispatch(pos, avail, t)
        self._recover(pos, avail, t)
        out, self._out = self._out, []
        return out

    # ---- lifecycle -----------------------------------------------------------------------
    def _set(self, ev: Event) -> None:
        self._events[ev.id] = ev
        self._out.append(StatusChange(ev))

    def _release(self, ev: Event, t: float) -> None:
        for u in ev.uavs:
            if self._busy.get(u) == ev.id:
                del self._busy[u]
                self._slot.pop(u, None)
                self._moving.pop(u, None)
            if self._reserved.get(u) == ev.id:
                del self._reserved[u]
                self._next_slot.pop(u, None)
        self._arrived.pop(ev.id, None)

    def _lost(self, avail: np.ndarray, t: float) -> None:
        for u in range(self.n):
            if avail[u]:
                continue
            self._moving.pop(u, None)
            for eid in {e for e in (self._busy.get(u), self._reserved.get(u)) if e is not None}:
                self.requeue(eid, f"UAV {u} taken away", t)

    def _arrivals(self, pos: np.ndarray, t: float) -> None:
        tol = self.config.arrive_tolerance
        for u, eid in list(self._busy.items()):
            if self._events[eid].status == EventState.ASSIGNED and u not in self._arrived[eid]:
                if np.linalg.norm(pos[u] - self._slot[u]) <= tol:
                    self.on_uav_arrived(u, t)
        for u, path in list(self._moving.items()):
            if u not in self._busy and np.linalg.norm(pos[u] - path[-1]) <= tol:
                del self._moving[u]

    def _finish(self, pos: np.ndarray, t: float) -> None:
        for eid in list(self._in_service):
            ev = self._events[eid]
            assert ev.service_start is not None  # in service: it has started
            if t < ev.service_start + ev.service_time - 1e-9:
                continue
            del self._in_service[eid]
            self._release(ev, t)
            self._set(ev.with_status(EventState.DONE, end_time=ev.service_start + ev.service_time))
            for u in ev.uavs:
                nxt = self._reserved.pop(u, None)
                if nxt is not None:
                    slot = self._next_slot.pop(u)
                    self._busy[u] = nxt
                    self._slot[u] = slot
                    try:
                        path = plan(self.grid, pos[u], slot, snap=self.snap, speeds_fn=self.speeds_fn)
                    except PlanningError as exc:
                        self.fail(nxt, f"UAV {u} cannot fly to it: {exc}", t)
                        continue
                    self._slot[u] = path.goal
                    self._emit_path(u, path, nxt)

    def _emit_path(self, u: int, path: PlannedPath, eid: str | None) -> None:
        self._moving[u] = path.waypoints
        self._out.append(GoTo(u, path, "event" if eid else "coverage", eid))

    # ---- dispatch ------------------------------------------------------------------------
    def _dispatch(self, pos: np.ndarray, avail: np.ndarray, t: float) -> None:
        for eid in list(self._queue):
            outcome = self._try(eid, pos, avail, t)
            if outcome != "wait":
                if eid in self._queue:      # fail() already removed it
                    self._queue.remove(eid)
            elif not self.config.allow_overtake:
                break

    def _try(self, eid: str, pos: np.ndarray, avail: np.ndarray, t: float) -> str:
        ev = self._events[eid]
        free = self.free_uavs(avail)
        n_cand = len(free)
        if self.config.use_busy:
            n_cand += sum(1 for u, b in self._busy.items()
                          if avail[u] and u not in self._reserved and self._events[b].status == EventState.IN_SERVICE)
        if n_cand < ev.m:       # cheap test first: a waiting event costs no search per tick
            return "wait"
        centre = to3(self.grid, ev.position)[0]
        cells = self.grid.locate_many(pos, max(self.snap, self.grid.inflation + self.grid.res))
        field = DistanceField(self.grid, centre, towards_cells=cells[avail], snap=self.snap,
                              what=f"event {eid}")
        goal = field.goal_point
        lengths = field.lengths(pos, cells)
        reach = np.isfinite(lengths) & avail
        if reach.sum() < ev.m:
            self.fail(eid, f"only {int(reach.sum())} UAVs can reach it, it needs {ev.m}", t)
            return "failed"
        cand = list(free)
        etas = [lengths[u] / self.speeds[u] for u in free]
        if self.config.use_busy:
            for u, beid in self._busy.items():
                bev = self._events[beid]
                if bev.status == EventState.IN_SERVICE and u not in self._reserved and reach[u]:
                    assert bev.service_start is not None  # in service: it has started
                    cand.append(u)
                    etas.append(max(0.0, bev.service_start + bev.service_time - t) + lengths[u] / self.speeds[u])
        if len(cand) < ev.m:
            return "wait"
        paths: dict[int, PlannedPath] = {}

        def path_of(i: int) -> np.ndarray:
            u = cand[i]
            if u not in paths:
                paths[u] = field.path_from(pos[u], speeds_fn=self.speeds_fn, cell=cells[u])
            return paths[u].waypoints

        others = [w for u, w in self._moving.items() if u not in cand]
        pick = choose(np.array(etas), ev.m, self.config.tie_tolerance, path_of, others,
                      end_radius=self.config.separation.distance, max_combinations=self.config.max_tie_combinations)
        if pick is None:
            return "wait"
        chosen = [cand[i] for i in pick]
        for i in pick:
            path_of(int(i))
        slots = event_slots(self.grid, self.config.separation, goal, [paths[u] for u in chosen], pos[chosen])
        for u, slot in zip(chosen, slots):
            if u in free:
                self._busy[u] = eid
                path = path_to_slot(self.grid, paths[u], pos[u], slot, self.snap, self.speeds_fn)
                self._slot[u] = path.goal        # where it will really end (snapped if need be)
                self._emit_path(u, path, eid)
            else:
                self._reserved[u] = eid
                self._next_slot[u] = slot
        self._arrived[eid] = set()
        self._set(ev.with_status(EventState.ASSIGNED, uavs=tuple(int(u) for u in chosen), assigned_time=t))
        return "assigned"

    # ---- re-coverage ---------------------------------------------------------------------
    def _recover(self, pos: np.ndarray, avail: np.ndarray, t: float) -> None:
        free = tuple(self.free_uavs(avail))
        if free == self._free_key:
            return
        newly = set(free) - set(self._free_key or ())
        self._free_key = free
        if self.home is not None:     # static placement: each newly free UAV flies to its own home
            for u in sorted(newly):
                if np.linalg.norm(pos[u] - self.home[u]) <= self.config.arrive_tolerance:
                    continue
                try:
                    self._emit_path(u, plan(self.grid, pos[u], self.home[u], snap=self.snap,
                                            speeds_fn=self.speeds_fn), None)
                except PlanningError as exc:
                    self._out.append(Notice(f"UAV {u} cannot fly home: {exc}"))
            return
        if self.coverage is None:
            return
        if not free:
            return
        try:
            spd = self.speeds[list(free)]
            coverage_cost = self.coverage_cost
            cost_fn = None if coverage_cost is None else (lambda p: coverage_cost(p, spd))
            rc = recover(self.grid, np.array(free), pos[list(free)], spd, self.coverage,
                         self.config.separation, self.snap, self.speeds_fn, cost_fn)
        except PlanningError as exc:
            self._out.append(Notice(f"re-coverage not possible: {exc}"))
            return
        self.recoverage_log.append((t, rc.total_length, rc.added_length, rc.added_cost))
        if rc.separated:
            extra = "" if rc.added_cost is None else f", coverage cost {rc.added_cost:+.4g}"
            self._out.append(Notice(f"re-coverage: {rc.separated} coincident positions separated, "
                                    f"total path length {rc.added_length:+.2f} m{extra}"))
        for u, path in zip(rc.uavs, rc.paths):
            self._emit_path(int(u), path, None)
