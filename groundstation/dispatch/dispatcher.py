"""First-come-first-served event handling (report sections I-A, II, V-D; Fig. 1, Fig. 17).

`Dispatcher` is a pure, clock-free state object: time, UAV positions and which UAVs are
flying and healthy are passed in; it returns actions (`GoTo` paths, `StatusChange`
snapshots to publish, `Notice`s). For each event, ONE distance field from the event gives
every UAV's path length; the m free UAVs with the shortest travel times go (ties prefer
non-crossing paths, selection.py). m UAVs cannot share a point, so they are given slots
around the event at the safe separation (geometry.spread).

Queue policy (`policy`):
- "fcfs" (default), as in the report: an event that cannot get m UAVs waits and so do all
  later ones (no overtaking), so a big event is never starved by small ones;
- "overtake" (the deprecated `allow_overtake = true` means the same): later events that can
  be served now go first (no bound: an event needing many UAVs can wait long);
- "sequential" (recommendation VIII, sequential.py): at every change the whole queue is
  planned, each UAV possibly serving a short sequence of events after its current work, to
  minimise the total waiting time; only the first leg of each UAV's plan is dispatched, the
  rest is planned again at the next change. Ageing rule: an event may be overtaken (a later
  event gets UAVs while it waits) during at most `max_overtake` seconds from the first time
  it was; then it is due: it heads the plan and is assigned at once (its busy UAVs reserved),
  and while a due event cannot be assigned (fewer than m UAVs free of reservations) no later
  event is. Its overtaken time (first overtaken -> assigned) is therefore at most
  `max_overtake` plus, only when reservations hold its UAVs, the end of the work they were
  reserved after. No event waits while m idle UAVs could start it as early as the plan
  would (they are sent).
Option `use_busy` (fcfs / overtake; the report's recommendation VIII): a UAV in service,
whose free time is known (service start + service time), is a candidate with travel time =
time until free + path length / speed; if chosen it is reserved and flies to the new event
when done. The sequential policy always plans with busy UAVs (also those still en route,
with their estimated end).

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
from groundstation.dispatch.recoverage import CoverageFn, FieldCache, recover
from groundstation.dispatch.selection import choose
from groundstation.dispatch.sequential import BIG, Plan, plan_queue, warm
from groundstation.dispatch.slots import event_slots, path_to_slot
from groundstation.planning import DistanceField, PlannedPath, PlanningError, PlanningGrid, plan
from groundstation.planning.path import SpeedsFn


@dataclass(frozen=True)
class DispatchConfig:
    """Dispatch settings (s, m)."""

    tie_tolerance: float = 0.05      # s: travel times this close to the m-th count as tied
    arrive_tolerance: float = 0.15   # m: a UAV this close to its slot has arrived
    use_busy: bool = False           # recommendation VIII: consider UAVs that will be free sooner
    allow_overtake: bool = False     # deprecated alias of policy = "overtake"
    policy: Literal["fcfs", "overtake", "sequential"] = "fcfs"
    max_overtake: float = 30.0       # s: sequential: how long an event may be overtaken before it is due
    plan_evaluations: int = 1000     # sequential: schedules evaluated per decision at most (deterministic)
    plan_budget: float = 0.015       # s: sequential: wall-clock guard of one plan
    plan_seed: int = 0               # sequential: seed of the plan's perturbations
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
        if self.policy not in ("fcfs", "overtake", "sequential"):
            raise ValueError(f"policy: must be 'fcfs', 'overtake' or 'sequential', got {self.policy!r}")
        if self.allow_overtake and self.policy == "sequential":
            raise ValueError("allow_overtake: a deprecated alias of policy = 'overtake'; it contradicts "
                             "policy = 'sequential' (drop allow_overtake)")
        if not (self.max_overtake >= 0 and np.isfinite(self.max_overtake)):
            raise ValueError(f"max_overtake: must be a finite number of seconds >= 0, got {self.max_overtake}")
        if not 1 <= self.plan_evaluations <= 1_000_000:
            raise ValueError(f"plan_evaluations: must be within 1..1000000, got {self.plan_evaluations}")
        if not self.plan_budget > 0:
            raise ValueError(f"plan_budget: must be positive, got {self.plan_budget}")
        self.separation.validate()

    @property
    def mode(self) -> Literal["fcfs", "overtake", "sequential"]:
        """The queue policy in force (`allow_overtake` counts as "overtake")."""
        return "overtake" if self.allow_overtake else self.policy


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
                 home=None, coverage_cost: Callable[[np.ndarray, np.ndarray], float] | None = None,
                 field_cache: FieldCache | None = None):
        self.grid = grid
        self.speeds = np.asarray(speeds, float).reshape(-1)
        self.n = len(self.speeds)
        self.config = config or DispatchConfig()
        self.config.validate()
        if self.config.mode == "sequential":
            warm()                  # the planner's kernels compiled now, not at the first decision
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
        self._open: dict[str, None] = {}      # ordered set of the events not done or failed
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
        self._orphans: set[int] = set()        # reserved UAVs whose current event was stopped
        self._fields: dict[str, DistanceField] = {}   # sequential: full distance field of each open event
        self._goals: dict[str, np.ndarray] = {}
        # re-coverage: complete distance fields of coverage targets (may be shared by dispatchers on one grid)
        self.target_fields = FieldCache() if field_cache is None else field_cache
        self.overtaken: dict[str, float] = {}  # event -> first time a later event got UAVs while it waited
        self.plan: Plan | None = None           # sequential: the last plan (queue order as in plan_ids)
        self.plan_ids: list[str] = []
        self.plan_seconds: list[float] = []     # sequential: wall time of each plan
        self._decisions = 0
        self._t_last = -np.inf
        self._wakes: list[float] = []           # sequential: planned departures of deferred UAVs
        self.deferred: set[int] = set()         # sequential: free UAVs the last plan sends later
        self._plan_key: tuple | None = None     # sequential: the state the last plan was made for
        self._t_plan = -np.inf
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

    def bound_uavs(self) -> set[int]:
        """UAVs of the events not yet done or failed (flying to, serving or reserved for one)."""
        return {u for eid in self._open for u in self._events[eid].uavs}

    def free_uavs(self, available) -> list[int]:
        avail = np.asarray(available, bool)
        return [u for u in range(self.n) if avail[u] and u not in self._busy and u not in self._reserved]

    def next_wake(self) -> float | None:
        """The next time the dispatcher must decide although nothing else changes (the
        sequential policy's ageing: an event becoming due), or None."""
        if self.config.mode != "sequential":
            return None
        times = [self.overtaken[e] + self.config.max_overtake for e in self._queue if e in self.overtaken]
        times = [w for w in times + self._wakes if w > self._t_last + 1e-9]
        return min(times) if times else None

    def next_wake_before(self, t: float) -> bool:
        """A due time or planned departure fell in (last plan, t]."""
        times = [self.overtaken[e] + self.config.max_overtake for e in self._queue if e in self.overtaken]
        return any(self._t_plan + 1e-9 < w <= t + 1e-9 for w in times + self._wakes)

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
        self._open[ev.id] = None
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

    def take_away(self, uav: int, t: float) -> None:
        """`uav` was taken from the mission since the last tick, maybe given back already (a
        geofence hold and return, an operator's goto then release): whatever it was flying to
        is no longer flown, so its event goes back to the front of the queue, and the free UAVs
        are re-placed at the next tick (its coverage point is lost too)."""
        self._moving.pop(uav, None)
        for eid in {e for e in (self._busy.get(uav), self._reserved.get(uav)) if e is not None}:
            self.requeue(eid, f"UAV {uav} taken away", t)
        self._free_key = None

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
        self._t_last = t
        if len(pos) != self.n or len(avail) != self.n:
            raise ValueError(f"tick: need {self.n} positions and availability flags")
        self._lost(avail, t)
        self._start_orphans(pos, t)
        self._arrivals(pos, t)
        self._finish(pos, t)
        if self.config.mode == "sequential":
            self._dispatch_sequential(pos, avail, t)
        else:
            self._dispatch(pos, avail, t)
        self._start_orphans(pos, t)
        self._recover(pos, avail, t)
        out, self._out = self._out, []
        return out

    # ---- lifecycle -----------------------------------------------------------------------
    def _set(self, ev: Event) -> None:
        if ev.status is EventState.ASSIGNED and ev.id in self._queue:
            for eid in self._queue[:self._queue.index(ev.id)]:    # every event it overtakes
                self.overtaken.setdefault(eid, float(ev.assigned_time if ev.assigned_time is not None else 0.0))
        if ev.status in FINAL:
            self._fields.pop(ev.id, None)
            self._goals.pop(ev.id, None)
            self._open.pop(ev.id, None)
        self._events[ev.id] = ev
        self._out.append(StatusChange(ev))

    def _release(self, ev: Event, t: float) -> None:
        for u in ev.uavs:
            if self._busy.get(u) == ev.id:
                del self._busy[u]
                self._slot.pop(u, None)
                self._moving.pop(u, None)
                if u in self._reserved:          # its next event is waiting for it: it goes now
                    self._orphans.add(u)
            if self._reserved.get(u) == ev.id:
                del self._reserved[u]
                self._next_slot.pop(u, None)
                self._orphans.discard(u)
        self._arrived.pop(ev.id, None)

    def _start_orphans(self, pos: np.ndarray, t: float) -> None:
        for u in sorted(self._orphans):
            if u in self._reserved and u not in self._busy:
                self._start_reserved(u, pos, t)
        self._orphans.clear()

    def _start_reserved(self, u: int, pos: np.ndarray, t: float) -> None:
        """UAV u (free now) flies to the event it was reserved for."""
        nxt = self._reserved.pop(u)
        slot = self._next_slot.pop(u)
        self._busy[u] = nxt
        self._slot[u] = slot
        try:
            path = plan(self.grid, pos[u], slot, snap=self.snap, speeds_fn=self.speeds_fn)
        except PlanningError as exc:
            self.fail(nxt, f"UAV {u} cannot fly to it: {exc}", t)
            return
        self._slot[u] = path.goal
        self._emit_path(u, path, nxt)

    def _lost(self, avail: np.ndarray, t: float) -> None:
        for u in range(self.n):
            if not avail[u] and (u in self._busy or u in self._reserved or u in self._moving):
                self.take_away(u, t)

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
                self._orphans.discard(u)
                if u in self._reserved and u not in self._busy:
                    self._start_reserved(u, pos, t)

    def _emit_path(self, u: int, path: PlannedPath, eid: str | None) -> None:
        self._moving[u] = path.waypoints
        self._out.append(GoTo(u, path, "event" if eid else "coverage", eid))

    # ---- dispatch ------------------------------------------------------------------------
    def _dispatch(self, pos: np.ndarray, avail: np.ndarray, t: float) -> None:
        # without use_busy an event needs m free UAVs: with fewer it waits (what _try would say,
        # with no side effect), so the queue, however long, costs one comparison per event, and
        # nothing once no UAV is free
        cheap = not self.config.use_busy
        n_free = len(self.free_uavs(avail)) if cheap else 0
        if cheap and n_free == 0:
            return
        for eid in list(self._queue):
            if cheap and self._events[eid].m > n_free:
                outcome = "wait"
            else:
                outcome = self._try(eid, pos, avail, t)
            if outcome != "wait":
                if eid in self._queue:      # fail() already removed it
                    self._queue.remove(eid)
                if cheap:
                    n_free = len(self.free_uavs(avail))
                    if n_free == 0:
                        return
            elif self.config.mode != "overtake":
                break

    # ---- sequential ----------------------------------------------------------------------
    def _field(self, eid: str) -> DistanceField:
        """The event's full distance field (sequential: kept while the event is open)."""
        f = self._fields.get(eid)
        if f is None:
            centre = to3(self.grid, self._events[eid].position)[0]
            f = DistanceField(self.grid, centre, snap=self.snap, what=f"event {eid}")
            self._fields[eid] = f
        return f

    def _goal(self, eid: str) -> np.ndarray:
        """Where the event's field ends (its point, or the free cell it snapped to)."""
        g = self._goals.get(eid)
        if g is None:
            g = self._goals[eid] = np.asarray(self._field(eid).goal_point, float)
        return g

    def _end_estimate(self, eid: str, t: float, pos: np.ndarray, memo: dict[str, float], depth: int = 0) -> float:
        """When event `eid` (assigned or in service) will end: service start + service time,
        the start estimated for an assigned one from its UAVs' remaining path lengths (and,
        for reserved UAVs, the end of the event they are finishing first)."""
        if eid in memo:
            return memo[eid]
        ev = self._events[eid]
        if ev.status is EventState.IN_SERVICE and ev.service_start is not None:
            end = ev.service_start + ev.service_time
        else:
            f = self._field(eid)
            start = t
            for v in ev.uavs:
                if self._busy.get(v) == eid:
                    if v not in self._arrived.get(eid, ()):
                        start = max(start, t + float(f.lengths(pos[v][None])[0]) / self.speeds[v])
                elif self._reserved.get(v) == eid:
                    cur = self._busy.get(v)
                    if cur is None or depth > 4:
                        start = max(start, t + float(f.lengths(pos[v][None])[0]) / self.speeds[v])
                    else:
                        before = self._end_estimate(cur, t, pos, memo, depth + 1)
                        start = max(start, before + float(f.lengths(self._slot[v][None])[0]) / self.speeds[v])
            end = start + ev.service_time
        memo[eid] = end
        return end

    def _dispatch_sequential(self, pos: np.ndarray, avail: np.ndarray, t: float) -> None:
        """Plan the queue (sequential.py) and dispatch the first leg of every UAV's plan."""
        cfg = self.config
        if not self._queue:
            self.plan, self.plan_ids, self._wakes, self.deferred = None, [], [], set()
            self._plan_key = None
            return
        # plan at every change only (the station ticks at the loop rate): new or removed
        # events, UAVs freed, taken, arriving or starting a service, a due time or a deferred
        # departure reached
        key = (tuple(self._queue), tuple(avail.tolist()), tuple(sorted(self._busy.items())),
               tuple(sorted(self._reserved.items())), tuple(self._in_service),
               tuple(sorted((e, len(a)) for e, a in self._arrived.items())))
        wake = self.next_wake_before(t)
        if key == self._plan_key and not wake:
            return
        self._plan_key = key
        free = self.free_uavs(avail)
        free_set = set(free)
        ready = np.full(self.n, np.inf)
        where = pos.copy()            # where each UAV is when it can leave (busy: its slot)
        memo: dict[str, float] = {}
        for u in range(self.n):
            if not avail[u] or u in self._reserved:
                continue
            if u in free_set:
                ready[u] = t
            elif u in self._busy:
                ready[u] = max(t, self._end_estimate(self._busy[u], t, pos, memo))
                where[u] = self._slot[u]
        queue = list(self._queue)
        goals = np.array([self._goal(e) for e in queue]).reshape(-1, 3)
        pts = np.vstack([pos, where, goals])
        cells = self.grid.locate_many(pts, max(self.snap, self.grid.inflation + self.grid.res))
        ok = cells >= 0
        off = np.full(len(pts), np.inf)
        off[ok] = np.linalg.norm(self.grid.horizontal(pts[ok]) - self.grid.centres_of_flat(cells[ok]), axis=1)
        dist = np.empty((len(pts), len(queue)))      # path length of each point to each queued event
        for k, eid in enumerate(queue):
            dist[:, k] = self._field(eid).dist[np.where(ok, cells, 0)] + off
        ids, cols = [], []
        for k, eid in enumerate(queue):
            ev = self._events[eid]
            reach = int((np.isfinite(dist[:self.n, k]) & avail).sum())
            if reach < ev.m:
                if avail.sum() >= ev.m:          # the UAVs are there but cannot get to it
                    self.fail(eid, f"only {reach} UAVs can reach it, it needs {ev.m}", t)
                continue                         # too few UAVs flying: it waits
            ids.append(eid)
            cols.append(k)
        if not ids:
            self.plan, self.plan_ids, self._wakes, self.deferred = None, [], [], set()
            return
        sel = np.array(cols)
        evs = [self._events[e] for e in ids]
        lead = dist[self.n:2 * self.n][:, sel] / self.speeds[:, None]
        hop = dist[2 * self.n:][sel][:, sel]
        due = np.array([e in self.overtaken and t >= self.overtaken[e] + cfg.max_overtake - 1e-9 for e in ids])
        self._decisions += 1
        self._t_plan = t
        plan = plan_queue(ready, lead, hop, self.speeds, [e.m for e in evs], [e.service_time for e in evs],
                          [e.arrival_time for e in evs], due, max_evals=cfg.plan_evaluations, budget=cfg.plan_budget,
                          seed=cfg.plan_seed * 1_000_003 + self._decisions)
        self.plan, self.plan_ids = plan, ids
        self.plan_seconds.append(plan.seconds)
        self._wakes = []
        deferred = self.deferred = set()   # free UAVs the plan sends later (to events that wait for busy ones)
        touched: set[int] = set()     # UAVs given to events earlier in the plan
        taken: set[int] = set()       # UAVs assigned in this decision
        blocked = False               # a due event could not be assigned: nothing later is
        for k in plan.order:
            eid, chosen = ids[k], [int(u) for u in plan.uavs[k]]
            before = set(touched)
            touched.update(chosen)
            if blocked or plan.start[k] >= BIG or before & set(chosen):
                blocked |= bool(due[k])
                continue             # not the first leg of each of its UAVs: planned again later
            busy = {u: (float(ready[u]), where[u]) for u in chosen if u not in free_set}
            if len(busy) == len(chosen) and not due[k]:
                continue             # nobody would fly now: decided when its UAVs are free
            if busy and not due[k]:  # free UAVs waiting for busy ones: they leave when they must
                leave = min(float(plan.start[k] - lead[u, k]) for u in chosen if u in free_set)
                if leave > t + cfg.tie_tolerance:
                    self._wakes.append(leave)
                    deferred.update(u for u in chosen if u in free_set)
                    continue
            cand = [u for u in free if u not in taken and u not in before]
            outcome = self._attempt(eid, pos, avail, t, cand, busy, field=self._fields[eid])
            if outcome == "assigned":
                taken.update(self._events[eid].uavs)
            if outcome != "wait":
                self._queue.remove(eid)
            elif due[k]:
                blocked = True
        if blocked:
            return
        for k in plan.order:          # no event waits while idle UAVs could start it as early as planned
            eid = ids[k]
            if eid not in self._queue:
                continue
            idle = [u for u in free if u not in taken and u not in deferred]
            m = self._events[eid].m
            if len(idle) < m:
                continue
            soonest = np.sort(t + lead[idle, k])[m - 1]
            if np.isfinite(soonest) and soonest <= plan.start[k] + cfg.tie_tolerance:
                outcome = self._attempt(eid, pos, avail, t, idle, {}, field=self._fields[eid])
                if outcome == "assigned":
                    taken.update(self._events[eid].uavs)
                if outcome != "wait":
                    self._queue.remove(eid)

    def _try(self, eid: str, pos: np.ndarray, avail: np.ndarray, t: float) -> str:
        """FCFS / overtake: the m closest free UAVs (and, with use_busy, UAVs in service)."""
        busy: dict[int, tuple[float, np.ndarray | None]] = {}
        if self.config.use_busy:
            for u, b in self._busy.items():
                bev = self._events[b]
                if avail[u] and u not in self._reserved and bev.status == EventState.IN_SERVICE:
                    assert bev.service_start is not None  # in service: it has started
                    busy[u] = (bev.service_start + bev.service_time, None)
        return self._attempt(eid, pos, avail, t, self.free_uavs(avail), busy)

    def _attempt(self, eid: str, pos: np.ndarray, avail: np.ndarray, t: float, free: list[int],
                 busy: dict[int, tuple[float, np.ndarray | None]], field: DistanceField | None = None) -> str:
        """Assign event `eid` to the m of the candidates that get there first: `free` UAVs
        fly now; `busy` ones (u -> (time it is free, where it then is; None: where it is now))
        are reserved and fly when their current event ends. Returns "assigned", "wait" or
        "failed" (fewer than m UAVs can reach it at all)."""
        ev = self._events[eid]
        if len(free) + len(busy) < ev.m:       # cheap test first: a waiting event costs no search per tick
            return "wait"
        cells = self.grid.locate_many(pos, max(self.snap, self.grid.inflation + self.grid.res))
        if field is None:
            centre = to3(self.grid, ev.position)[0]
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
        for u, (ready, where) in busy.items():
            if reach[u]:
                length = lengths[u] if where is None else field.lengths(np.asarray(where)[None])[0]
                cand.append(u)
                etas.append(max(0.0, ready - t) + length / self.speeds[u])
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
        free_set = set(free)
        for i in pick:
            path_of(int(i))
        slots = event_slots(self.grid, self.config.separation, goal, [paths[u] for u in chosen], pos[chosen],
                            speeds=self.speeds[chosen], etas=np.array([etas[i] for i in pick]))
        for u, slot in zip(chosen, slots):
            if u in free_set:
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
                         self.config.separation, self.snap, self.speeds_fn, cost_fn, self.target_fields)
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
