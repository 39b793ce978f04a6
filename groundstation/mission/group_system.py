"""The group system (report section II, Fig. 1; section V-D, Fig. 17): a client of the loop.

A fleet listener that, every tick, hands the `Dispatcher` what changed (events that have
arrived, from a seeded Poisson stream and from the bus/CLI; UAV positions; which UAVs it
may use) and carries its decisions out through the fleet as the `mission` command source:
the m closest free UAVs go to each event (first come first served) and the rest re-cover
(`CoverageTable`). Every event status change and coverage change goes on the bus.

It uses only the drones the command authority lets it command (nobody or the mission holds
them) that are hovering or flying. A drone a failsafe or the operator takes leaves the pool
at once (the authority tells it); its event goes back to the front of the queue and is
reassigned to the next closest UAVs; a drone given back in the air rejoins the pool; a
drone that lands for good leaves the coverage count. No event stays bound to a drone that
is not flying it.

Decisions run off the loop thread when the clock is paced to the wall clock (a worker
thread; the path searches are numba kernels that release the GIL): the loop keeps its rate
while the group system thinks, and applies a decision in the first tick after it is ready.
In a lockstep simulation the decision is applied in the tick that asked for it
(deterministic for a seed).
"""
from __future__ import annotations

import logging
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from groundstation.bus import messages as msg
from groundstation.core.arena import Arena
from groundstation.core.errors import UserError
from groundstation.coverage import CoverageTable, FleetSpec, Scenario
from groundstation.dispatch import Dispatcher, Event, EventError, GoTo, Notice, StatusChange, poisson_events
from groundstation.dispatch.events import FINAL, EventState, validate_event
from groundstation.loop.fleet import Fleet
from groundstation.loop.statemachine import State
from groundstation.mission.config import MissionSection
from groundstation.planning import PlanningError, PlanningGrid

log = logging.getLogger(__name__)


def coverage_scenario(arena: Arena, mission: MissionSection, speeds: np.ndarray) -> Scenario:
    """The coverage problem of the station's arena: the horizontal plane of a 2-D arena."""
    return Scenario(arena=arena, events=list(mission.events),
                    fleet=FleetSpec(n=len(speeds), speed=[float(s) for s in speeds]))


MISSION = "mission"  # the command source of the group system (loop/authority.py)


@dataclass
class Decision:
    """What one decision is made from (a snapshot taken in the loop thread) and what came of it."""

    t: float
    positions: np.ndarray
    available: np.ndarray
    events: list[Event]
    refused: list[tuple[int, str]]
    asked: float = field(default_factory=time.perf_counter)  # wall clock, for the decision latency
    actions: list = field(default_factory=list)


class GroupSystem:
    """Events -> dispatch -> paths, and re-coverage of the free UAVs, as a client of the loop."""

    def __init__(self, fleet: Fleet, mission: MissionSection, publish, seed: int = 1,
                 progress: bool = True, threaded: bool | None = None) -> None:
        self.fleet = fleet
        self.mission = mission
        self.publish = publish
        cfg = fleet.cfg
        self.speeds = np.array([d.speed for d in cfg.drones], dtype=float)
        self.grid = PlanningGrid(cfg.arena, mission.planner)
        self.table = CoverageTable(coverage_scenario(cfg.arena, mission, self.speeds), method=mission.coverage_method,
                                   restarts=mission.coverage_restarts, seed=seed,
                                   cache_dir=mission.coverage_cache or None, progress=progress)
        self.dispatcher = Dispatcher(self.grid, self.speeds, mission.dispatch, coverage=self.table.positions_for)
        self.enabled = mission.enabled
        self.pending: list[Event] = []  # generated events not yet arrived, by arrival time
        self._stream_seed = seed
        self.started_at: float | None = None
        self.history: dict[str, Event] = {}  # the latest snapshot of every event (loop thread)
        self.goals: dict[int, np.ndarray] = {}
        self._ids = 0
        self._arrived: list[Event] = []  # arrived, not yet handed to the dispatcher
        self._refused: list[tuple[int, str]] = []  # paths the loop refused since the last decision
        self._taken: set[int] = set()  # UAVs taken from the mission since the last decision
        self._job: Future | None = None
        self._decision: Decision | None = None
        paced = bool(getattr(fleet.clock, "realtime", False))
        self.threaded = paced if threaded is None else threaded
        self._worker = ThreadPoolExecutor(1, thread_name_prefix="group-decisions") if self.threaded else None
        self.decision_seconds: list[float] = []  # wall time of each decision that had work
        self.decision_latency: list[float] = []  # event handed in -> its paths sent (wall s)
        self._event_asked: dict[str, float] = {}
        fleet.authority.listeners.append(self._on_owner_change)

    # ---- inputs ---------------------------------------------------------------------------
    def start_stream(self, t0: float) -> None:
        m = self.mission
        if m.event_count > 0:
            self.pending = poisson_events(self.fleet.cfg.arena, m.events, m.event_rate, seed=self._stream_seed,
                                          count=m.event_count, start=t0 + m.first_event,
                                          service_time=m.service_time, service=m.service)

    def add_event(self, position: list[float], m: int, service: float) -> str:
        """An event from the bus or CLI, arriving now: validated here (EventError with the reason,
        no id used up), handed to the dispatcher at the next decision. Returns its id."""
        t = self.fleet.clock.now()
        eid = f"e{self._ids + 1}"  # the stream's events are p1, p2, ...
        ev = validate_event(Event(id=eid, position=tuple(position), m=m, service_time=service, arrival_time=t),
                            self.grid.arena, self.dispatcher.n)
        try:
            self.grid.locate(ev.position, f"event {ev.id}", self.dispatcher.snap)
        except PlanningError as exc:
            raise EventError(f"event {ev.id}: cannot be served safely: {exc}") from None
        self._ids += 1
        self._arrived.append(ev)
        return eid

    def set_enabled(self, on: bool) -> None:
        self.enabled = on

    def release_all(self) -> None:
        """Give back every drone the mission holds (the mission is over or paused for good)."""
        for i in self.fleet.authority.held_by(MISSION):
            self.fleet.authority.release(i, MISSION)

    def close(self) -> None:
        if self._worker is not None:
            self._worker.shutdown(wait=True, cancel_futures=True)

    def _on_owner_change(self, i: int, old: str | None, new: str | None) -> None:
        """The authority's event: a drone taken from the mission leaves the pool at once."""
        if old == MISSION and new not in (None, MISSION):
            self._taken.add(i)
            self.goals.pop(i, None)

    # ---- the tick -------------------------------------------------------------------------
    def available(self) -> np.ndarray:
        """The UAVs the mission may use: hovering or flying, held by nobody or by the mission."""
        may = self.fleet.authority.may
        return np.array([s in (State.HOVERING, State.FLYING) and may(i, MISSION)
                         for i, s in enumerate(self.fleet.states)])

    def __call__(self, fleet: Fleet) -> None:
        if not self.enabled or fleet.estimate is None:
            return
        t = fleet.clock.now()
        if self.started_at is None:
            self.started_at = t
            self.start_stream(t)
        while self.pending and self.pending[0].arrival_time <= t:
            self._arrived.append(self.pending.pop(0))
        if self._job is not None:
            if not self._job.done():
                return
            self._apply(self._job.result())
            self._job = None
        d = Decision(t, np.array(fleet.estimate.position, dtype=float), self.available(), self._arrived,
                     self._refused)
        self._arrived, self._refused, self._taken = [], [], set()
        for ev in d.events:
            self._event_asked[ev.id] = d.asked
        if self._worker is None:
            self._apply(self._decide(d))
        else:
            self._job = self._worker.submit(self._decide, d)

    def _decide(self, d: Decision) -> Decision:
        """The dispatcher's work (the worker thread when threaded; touches only the dispatcher)."""
        w0 = time.perf_counter()
        disp = self.dispatcher
        for ev in d.events:
            try:
                disp.submit(ev)
            except EventError as exc:
                d.actions.append(Notice(f"event refused: {exc}"))
        for u, reason in d.refused:
            disp.refuse(u, reason, d.t)
        d.actions.extend(disp.tick(d.t, d.positions, d.available))
        if d.events or d.refused or any(not isinstance(a, StatusChange) for a in d.actions):
            self.decision_seconds.append(time.perf_counter() - w0)
        return d

    def _apply(self, d: Decision) -> None:
        """Carry a decision out (loop thread): paths as the mission source, statuses on the bus."""
        t = self.fleet.clock.now()
        coverage_moves = False
        for a in d.actions:
            if isinstance(a, GoTo):
                self._fly(a)
                coverage_moves |= a.purpose == "coverage"
                if a.event_id is not None and a.event_id in self._event_asked:
                    self.decision_latency.append(time.perf_counter() - self._event_asked.pop(a.event_id))
            elif isinstance(a, StatusChange):
                self._publish_event(a.event, t)
            elif isinstance(a, Notice):
                self.fleet.alert(None, "group", a.text, "info")
        if coverage_moves:
            self._publish_coverage(t, d.available)

    def _fly(self, a: GoTo) -> None:
        f = self.fleet
        i = a.uav
        task = f"event {a.event_id}" if a.purpose == "event" else "coverage"
        if i in self._taken or not (f.states[i] in (State.HOVERING, State.FLYING) and f.authority.may(i, MISSION)):
            return  # taken while the decision was made: the next decision sees it unavailable
        try:
            f.fly_path(i, a.path.waypoints, task=task, source=MISSION)
            self.goals[i] = a.path.waypoints[-1]
        except (UserError, ValueError) as exc:
            self._refused.append((i, str(exc)))
            f.alert(i, "path_refused", f"{task}: {exc}")

    def _publish_event(self, ev: Event, t: float) -> None:
        self.history[ev.id] = ev
        names = self.fleet.names
        self.publish(self.fleet.keys.event(ev.id), msg.EventStatus(
            t=t, id=ev.id, position=[round(float(v), 4) for v in ev.position], m=ev.m, service=ev.service_time,
            arrival=ev.arrival_time, status=ev.status.value, uavs=[names[u] for u in ev.uavs], reason=ev.reason,
            waiting_time=-1.0 if ev.waiting_time is None else round(float(ev.waiting_time), 4)))

    def _publish_coverage(self, t: float, available: np.ndarray) -> None:
        busy = {u for e in self.history.values() if e.status not in FINAL for u in e.uavs}
        free = [u for u in range(len(available)) if available[u] and u not in busy]
        if not free:
            return
        goals = np.array([self.goals.get(u, self.fleet.targets[u]) for u in free], dtype=float)
        cost = self.table.cost_for(self.speeds[free])
        names = [self.fleet.names[u] for u in free]
        self.publish(self.fleet.keys.coverage, msg.Coverage(
            t=t, uavs=names, positions=np.round(goals, 3).tolist(), cost=round(cost, 5), enabled=self.enabled))
        self._publish_regions(t, goals, names, self.speeds[free])

    def _publish_regions(self, t: float, goals: np.ndarray, names: list[str], speeds: np.ndarray) -> None:
        """Z^1 and Z^2 of the free UAVs at their new coverage points, for the console's map."""
        from groundstation.bus.regions import Regions, regions_key
        from groundstation.coverage import ranks

        arena = self.fleet.cfg.arena
        r = ranks(self.table.problem, goals[:, : arena.dim], speeds, M=min(2, len(names)))
        self.publish(regions_key(self.fleet.keys.prefix),
                     Regions.from_ranks(t, r, arena.free_mask, arena.resolution, names))

    # ---- results --------------------------------------------------------------------------
    @property
    def events(self) -> dict[str, Event]:
        """Every event handed to the dispatcher, as last published (loop thread)."""
        return dict(self.history)

    @property
    def finished(self) -> bool:
        """No event left to arrive or to hand in, no decision in flight, every event done or failed."""
        return (not self.pending and not self._arrived and self._job is None
                and all(e.status in FINAL for e in self.history.values()))

    def waiting_times(self) -> np.ndarray:
        return np.array([e.waiting_time for e in self.history.values()
                         if e.status == EventState.DONE and e.waiting_time is not None])
