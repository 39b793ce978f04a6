"""The group system (report section II, Fig. 1; section V-D, Fig. 17) inside the station.

A fleet listener that, every tick: submits events that have arrived (a seeded Poisson
stream and events from the bus/CLI), lets the `Dispatcher` send the m closest free UAVs
(first come first served) and re-place the rest at the optimal coverage for the free
UAVs (`CoverageTable`), carries the resulting paths out through the fleet, and publishes
every event status change and coverage change on the bus.
"""
from __future__ import annotations

import logging

import numpy as np

from groundstation.bus import messages as msg
from groundstation.core.arena import Arena
from groundstation.core.errors import UserError
from groundstation.coverage import CoverageTable, FleetSpec, Scenario
from groundstation.dispatch import Dispatcher, Event, EventError, GoTo, Notice, StatusChange, poisson_events
from groundstation.dispatch.events import FINAL, EventState
from groundstation.loop.fleet import Fleet
from groundstation.loop.statemachine import State
from groundstation.mission.config import MissionSection
from groundstation.planning import PlanningGrid

log = logging.getLogger(__name__)


def coverage_scenario(arena: Arena, mission: MissionSection, speeds: np.ndarray) -> Scenario:
    """The coverage problem of the station's arena: the horizontal plane of a 2-D arena."""
    return Scenario(arena=arena, events=list(mission.events),
                    fleet=FleetSpec(n=len(speeds), speed=[float(s) for s in speeds]))


class GroupSystem:
    """Events -> dispatch -> paths, and re-coverage of the free UAVs, as a fleet listener."""

    def __init__(self, fleet: Fleet, mission: MissionSection, publish, seed: int = 1,
                 progress: bool = True) -> None:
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
        self.history: dict[str, Event] = {}
        self.goals: dict[int, np.ndarray] = {}

    # ---- inputs ---------------------------------------------------------------------------
    def start_stream(self, t0: float) -> None:
        m = self.mission
        if m.event_count > 0:
            self.pending = poisson_events(self.fleet.cfg.arena, m.events, m.event_rate, seed=self._stream_seed,
                                          count=m.event_count, start=t0 + m.first_event,
                                          service_time=m.service_time, service=m.service)

    def add_event(self, position: list[float], m: int, service: float) -> str:
        """An event from the bus or CLI, arriving now. Returns its id; EventError if refused."""
        t = self.fleet.clock.now()
        ev = Event(id=self.dispatcher.next_id(), position=tuple(position), m=m, service_time=service, arrival_time=t)
        return self.dispatcher.submit(ev)

    def set_enabled(self, on: bool) -> None:
        self.enabled = on

    # ---- the tick -------------------------------------------------------------------------
    def available(self) -> np.ndarray:
        """Flying and healthy: hovering or flying (not taking off, landing, lost, emergency)."""
        return np.array([s in (State.HOVERING, State.FLYING) for s in self.fleet.states])

    def __call__(self, fleet: Fleet) -> None:
        if not self.enabled or fleet.estimate is None:
            return
        t = fleet.clock.now()
        if self.started_at is None:
            self.started_at = t
            self.start_stream(t)
        while self.pending and self.pending[0].arrival_time <= t:
            ev = self.pending.pop(0)
            try:
                self.dispatcher.submit(ev)
            except EventError as exc:
                fleet.alert(None, "event_refused", str(exc))
        actions = self.dispatcher.tick(t, fleet.estimate.position, self.available())
        coverage_moves: list[GoTo] = []
        for a in actions:
            if isinstance(a, GoTo):
                self._fly(a)
                if a.purpose == "coverage":
                    coverage_moves.append(a)
            elif isinstance(a, StatusChange):
                self._publish_event(a.event, t)
            elif isinstance(a, Notice):
                fleet.alert(None, "group", a.text, "info")
        if coverage_moves:
            self._publish_coverage(t)

    def _fly(self, a: GoTo) -> None:
        f = self.fleet
        i = a.uav
        task = f"event {a.event_id}" if a.purpose == "event" else "coverage"
        if f.states[i] not in (State.HOVERING, State.FLYING):
            return
        try:
            f.fly_path(i, a.path.waypoints, task=task)
            self.goals[i] = a.path.waypoints[-1]
        except (UserError, ValueError) as exc:
            f.alert(i, "path_refused", f"{task}: {exc}")

    def _publish_event(self, ev: Event, t: float) -> None:
        self.history[ev.id] = ev
        names = self.fleet.names
        self.publish(self.fleet.keys.event(ev.id), msg.EventStatus(
            t=t, id=ev.id, position=[round(float(v), 4) for v in ev.position], m=ev.m, service=ev.service_time,
            arrival=ev.arrival_time, status=ev.status.value, uavs=[names[u] for u in ev.uavs], reason=ev.reason,
            waiting_time=-1.0 if ev.waiting_time is None else round(float(ev.waiting_time), 4)))

    def _publish_coverage(self, t: float) -> None:
        free = self.dispatcher.free_uavs(self.available())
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
    def finished(self) -> bool:
        """No generated event left to arrive and every known event done or failed."""
        return not self.pending and all(e.status in FINAL for e in self.dispatcher.events.values())

    def waiting_times(self) -> np.ndarray:
        return np.array([e.waiting_time for e in self.dispatcher.events.values()
                         if e.status == EventState.DONE and e.waiting_time is not None])
