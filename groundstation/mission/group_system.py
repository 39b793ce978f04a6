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

A decision is asked for at once when something changed (an event arrived, a path was
refused, a drone was taken or the pool changed), otherwise every `decision_period` s (UAVs
arriving at their slots, services ending).
Decisions run off the loop thread when the clock is paced to the wall clock: in a process
of their own (mission/decisions.py), so the searches never hold the loop's GIL; the loop
keeps its rate while the group system thinks and applies a decision in the first tick
after it is ready. In a lockstep simulation the decision is made and applied in the tick
that asked for it (deterministic for a seed).
"""
from __future__ import annotations

import logging
import time
from types import MappingProxyType

import numpy as np

from groundstation.bus import messages as msg
from groundstation.core.errors import UserError
from groundstation.coverage import CoverageTable
from groundstation.dispatch import Event, EventError, GoTo, Notice, StatusChange, poisson_stream
from groundstation.dispatch.events import FINAL, EventState, validate_event
from groundstation.loop.fleet import Fleet
from groundstation.loop.statemachine import State
from groundstation.mission.config import MissionSection
from groundstation.mission.decisions import Decision, InlineDecisions, MakerSpec, ProcessDecisions, coverage_scenario
from groundstation.planning import PlanningError, PlanningGrid

log = logging.getLogger(__name__)

MISSION = "mission"  # the command source of the group system (loop/authority.py)
APPLY_BUDGET = 1e-3  # s of a paced tick spent carrying a decision out; the rest waits a tick
MISSION_STATES = frozenset((State.HOVERING, State.FLYING))  # where the mission may use a UAV


class GroupSystem:
    """Events -> dispatch -> paths, and re-coverage of the free UAVs, as a client of the loop."""

    def __init__(self, fleet: Fleet, mission: MissionSection, publish, seed: int = 1,
                 progress: bool = True, offload: bool | None = None) -> None:
        self.fleet = fleet
        self.mission = mission
        self.publish = publish
        cfg = fleet.cfg
        self.speeds = np.array([d.speed for d in cfg.drones], dtype=float)
        self.grid = PlanningGrid(cfg.arena, mission.planner)  # to check events where they arrive
        d = mission.dispatch
        self.snap = self.grid.inflation + self.grid.res if d.snap is None else d.snap
        self._seed, self._progress = seed, progress
        spec = MakerSpec(cfg.arena, mission, tuple(float(v) for v in self.speeds), tuple(fleet.names), seed, progress)
        paced = bool(getattr(fleet.clock, "realtime", False))
        self.offloaded = paced if offload is None else offload
        self.decisions: InlineDecisions | ProcessDecisions = (ProcessDecisions(spec) if self.offloaded
                                                               else InlineDecisions(spec))
        self.enabled = mission.enabled
        m = mission  # the mission's own stream, drawn now (not in a tick); its events are made as they arrive
        self.stream = (poisson_stream(cfg.arena, m.events, m.event_rate, seed=seed, count=m.event_count,
                                      service_time=m.service_time, service=m.service) if m.event_count > 0 else None)
        self._next = 0  # the stream's next event to arrive
        self._stream_start = 0.0  # station time of the stream's start (set when the mission starts)
        self.started_at: float | None = None
        self.history: dict[str, Event] = {}  # the latest snapshot of every event (loop thread)
        # the events not yet done or failed, by status (kept with `history`: nothing per tick scans it)
        self._open: dict[EventState, dict[str, Event]] = {s: {} for s in EventState if s not in FINAL}
        self.goals: dict[int, np.ndarray] = {}
        self._ids = 0
        self._arrived: list[Event] = []  # arrived, not yet handed to the dispatcher
        self._refused: list[tuple[int, str]] = []  # paths the loop refused since the last decision
        self._taken: set[int] = set()  # UAVs taken from the mission since the last decision
        self._in_flight = False
        self._applying: Decision | None = None  # a decision being carried out over several ticks
        self._applied = 0  # how many of its actions are done
        self._last_decision = -np.inf
        self._last_available = np.zeros(0, dtype=bool)
        self._table: CoverageTable | None = None
        self.decision_seconds: list[float] = []  # wall time of each decision that had work
        # wall s from the loop handing new events to a decision to that decision's paths sent (its
        # own latency: an event that then waits in the queue for free UAVs adds waiting time, not this)
        self.decision_latency: list[float] = []
        fleet.authority.listeners.append(self._on_owner_change)

    def warm_up(self) -> None:
        """Build the coverage table of the whole fleet now (before take-off)."""
        self.decisions.warm_up()

    @property
    def table(self) -> CoverageTable:
        """The coverage table (for figures; the decisions have their own, built from the same disk cache)."""
        if self._table is None:
            if isinstance(self.decisions, InlineDecisions):
                self._table = self.decisions.maker.table
            else:
                m = self.mission
                self._table = CoverageTable(coverage_scenario(self.fleet.cfg.arena, m, self.speeds),
                                            method=m.coverage_method, restarts=m.coverage_restarts, seed=self._seed,
                                            cache_dir=m.coverage_cache or None, progress=self._progress)
        return self._table

    # ---- inputs ---------------------------------------------------------------------------
    def start_stream(self, t0: float) -> None:
        """The stream's first event arrives `[mission] first_event` s after `t0`."""
        self._stream_start = t0 + self.mission.first_event

    @property
    def pending(self) -> int:
        """Events of the mission's stream not yet arrived."""
        return 0 if self.stream is None else len(self.stream) - self._next

    def add_event(self, position: list[float], m: int, service: float) -> str:
        """An event from the bus or CLI, arriving now: validated here (EventError with the reason,
        no id used up), handed to the dispatcher at the next decision. Returns its id."""
        t = self.fleet.clock.now()
        eid = f"e{self._ids + 1}"  # the stream's events are p1, p2, ...
        ev = validate_event(Event(id=eid, position=tuple(position), m=m, service_time=service, arrival_time=t),
                            self.grid.arena, len(self.speeds))
        try:
            self.grid.locate(ev.position, f"event {ev.id}", self.snap)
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
        self.decisions.close()

    def _on_owner_change(self, i: int, old: str | None, new: str | None) -> None:
        """The authority's event: a drone taken from the mission leaves the pool at once."""
        if old == MISSION and new not in (None, MISSION):
            self._taken.add(i)
            self.goals.pop(i, None)

    # ---- the tick -------------------------------------------------------------------------
    def available(self) -> np.ndarray:
        """The UAVs the mission may use: hovering or flying, held by nobody or by the mission."""
        return self.fleet.states.mask(MISSION_STATES) & self.fleet.authority.may_all(MISSION)

    def __call__(self, fleet: Fleet) -> None:
        if not self.enabled or fleet.estimate is None:
            return
        t = fleet.clock.now()
        if self.started_at is None:
            self.started_at = t
            self.start_stream(t)
        stream = self.stream
        while stream is not None and self._next < len(stream) and self._stream_start + stream.offsets[self._next] <= t:
            self._arrived.append(stream.event(self._next, self._stream_start))
            self._next += 1
        if self._in_flight:
            if self._applying is None:
                self._applying = self.decisions.poll()
                if self._applying is None:
                    return  # still thinking: the loop goes on at its rate
            if not self._apply(self._applying, APPLY_BUDGET):
                return  # the rest of this decision in the next tick
            self._applying, self._in_flight = None, False
        available = self.available()
        changed = bool(self._arrived or self._refused or self._taken) or not np.array_equal(available, self._last_available)
        if not changed and t - self._last_decision < self.mission.decision_period - 1e-9:
            return  # nothing new: the next look at arrivals and service ends comes with the period
        self._last_decision, self._last_available = t, available
        d = Decision(t, np.array(fleet.estimate.position, dtype=float), available, self._arrived,
                     self._refused, sorted(self._taken))
        self._arrived, self._refused, self._taken = [], [], set()
        self.decisions.submit(d)
        self._in_flight = True
        if isinstance(self.decisions, InlineDecisions):  # lockstep: applied in the tick that asked
            self._in_flight = False
            done = self.decisions.poll()
            if done is not None:
                self._apply(done)

    def _apply(self, d: Decision, budget: float | None = None) -> bool:
        """Carry a decision out (loop thread): paths as the mission source, statuses on the bus.
        With a `budget` (s of this tick), stop once it is spent (after at least one action) and
        return False: the next tick goes on from there (a paced loop never carries a ten-path
        decision out in one tick). True once the whole decision is applied."""
        t = self.fleet.clock.now()
        w0 = time.perf_counter()
        actions, first = d.actions, self._applied
        while self._applied < len(actions):
            if budget is not None and self._applied > first and time.perf_counter() - w0 > budget:
                return False  # (at least one action a tick)
            a = actions[self._applied]
            self._applied += 1
            if isinstance(a, GoTo):
                self._fly(a)
            elif isinstance(a, StatusChange):
                self._publish_event(a.event, t)
            elif isinstance(a, Notice):
                self.fleet.alert(None, "group", a.text, "info")
        self._applied = 0
        if d.seconds:
            self.decision_seconds.append(d.seconds)
        if d.events:
            self.decision_latency.append(time.perf_counter() - d.asked)
        if d.coverage is not None:
            self.publish(self.fleet.keys.coverage, msg.Coverage(t=t, uavs=d.coverage.uavs, positions=d.coverage.positions,
                                                                cost=d.coverage.cost, enabled=self.enabled))
        if d.regions is not None:
            from groundstation.bus.regions import regions_key
            self.publish(regions_key(self.fleet.keys.prefix), d.regions)
        return True

    def _fly(self, a: GoTo) -> None:
        f = self.fleet
        i = a.uav
        task = f"event {a.event_id}" if a.purpose == "event" else "coverage"
        if i in self._taken or not (f.states[i] in MISSION_STATES and f.authority.may(i, MISSION)):
            return  # taken while the decision was made: the next decision sees it unavailable
        try:
            f.fly_path(i, a.path.waypoints, task=task, source=MISSION)
            self.goals[i] = a.path.waypoints[-1]
        except (UserError, ValueError) as exc:
            self._refused.append((i, str(exc)))
            f.alert(i, "path_refused", f"{task}: {exc}")

    def _publish_event(self, ev: Event, t: float) -> None:
        old = self.history.get(ev.id)
        if old is not None and old.status not in FINAL:
            del self._open[old.status][ev.id]
        self.history[ev.id] = ev
        if ev.status not in FINAL:
            self._open[ev.status][ev.id] = ev
        names = self.fleet.names
        self.publish(self.fleet.keys.event(ev.id), msg.EventStatus(
            t=t, id=ev.id, position=[round(float(v), 4) for v in ev.position], m=ev.m, service=ev.service_time,
            arrival=ev.arrival_time, status=ev.status.value, uavs=[names[u] for u in ev.uavs], reason=ev.reason,
            waiting_time=-1.0 if ev.waiting_time is None else round(float(ev.waiting_time), 4)))

    # ---- results --------------------------------------------------------------------------
    @property
    def events(self) -> dict[str, Event]:
        """Every event handed to the dispatcher, as last published (loop thread)."""
        return dict(self.history)

    def in_status(self, status: EventState) -> MappingProxyType[str, Event]:
        """The events whose last published status is `status` (queued, assigned or in service),
        a read-only view of the group system's index: cheap at every tick however long the history."""
        return MappingProxyType(self._open[status])

    @property
    def final_count(self) -> int:
        """Events handed to the dispatcher that are done or failed."""
        return len(self.history) - sum(len(d) for d in self._open.values())

    @property
    def finished(self) -> bool:
        """No event left to arrive or to hand in, no decision in flight, every event done or failed."""
        return (not self.pending and not self._arrived and not self._in_flight
                and not any(self._open.values()))

    def waiting_times(self) -> np.ndarray:
        return np.array([e.waiting_time for e in self.history.values()
                         if e.status == EventState.DONE and e.waiting_time is not None])
