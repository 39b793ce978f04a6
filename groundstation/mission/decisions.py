"""Where the group system's decisions are made: inline (lockstep simulation, deterministic)
or in a separate process (a paced loop: the searches never share the loop's GIL).

A `Decision` is a snapshot the loop thread takes (time, UAV positions, which UAVs the
mission may use, events that arrived, paths the loop refused); `DecisionMaker.decide`
runs the dispatcher on it (dispatch of the m closest UAVs, re-coverage of the free ones)
and returns it with the actions to carry out, plus the coverage and region messages to
publish when the free UAVs were re-placed. The maker owns the dispatcher and the coverage
table: nothing else touches them, so the process needs no locks.
"""
from __future__ import annotations

import logging
import multiprocessing as mp
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from groundstation.bus import messages as msg
from groundstation.bus.regions import Regions
from groundstation.core.arena import Arena
from groundstation.coverage import CoverageTable, FleetSpec, Scenario, ranks
from groundstation.dispatch import Dispatcher, Event, EventError, GoTo, Notice, StatusChange
from groundstation.mission.config import MissionSection
from groundstation.planning import PlanningGrid

log = logging.getLogger(__name__)

# the decision process's nice value: beside the loop on a busy core it yields (its weight is a
# tenth of the loop's), on an idle machine it still gets every cycle it wants
DECISION_NICE = 10


def coverage_scenario(arena: Arena, mission: MissionSection, speeds: np.ndarray) -> Scenario:
    """The coverage problem of the station's arena (the horizontal plane of a 2-D arena) under
    the mission's coverage objective (`[mission] objective`)."""
    return Scenario(arena=arena, events=list(mission.events),
                    fleet=FleetSpec(n=len(speeds), speed=[float(s) for s in speeds]), objective=mission.objective)


@dataclass
class Decision:
    """What one decision is made from (a snapshot taken in the loop thread) and what came of it."""

    t: float
    positions: np.ndarray
    available: np.ndarray
    events: list[Event]
    refused: list[tuple[int, str]]
    taken: list[int] = field(default_factory=list)  # UAVs taken from the mission since the last decision
    asked: float = field(default_factory=time.perf_counter)  # wall clock when the loop asked
    actions: list = field(default_factory=list)
    seconds: float = 0.0  # wall time the dispatcher took (0: nothing to decide)
    coverage: msg.Coverage | None = None  # when the free UAVs were re-placed
    regions: Regions | None = None


@dataclass(frozen=True)
class MakerSpec:
    """Everything a decision maker is built from (picklable: it crosses into the process)."""

    arena: Arena
    mission: MissionSection
    speeds: tuple[float, ...]
    names: tuple[str, ...]
    seed: int = 1
    progress: bool = True


class DecisionMaker:
    """The dispatcher and the coverage table of one group system."""

    def __init__(self, spec: MakerSpec) -> None:
        m = spec.mission
        self.spec = spec
        self.speeds = np.array(spec.speeds, dtype=float)
        self.grid = PlanningGrid(spec.arena, m.planner)
        self.table = CoverageTable(coverage_scenario(spec.arena, m, self.speeds), method=m.coverage_method,
                                   restarts=m.coverage_restarts, seed=spec.seed,
                                   cache_dir=m.coverage_cache or None, progress=spec.progress)
        self.dispatcher = Dispatcher(self.grid, self.speeds, m.dispatch, coverage=self.table.positions_for)
        self.goals: dict[int, np.ndarray] = {}

    def warm_up(self) -> None:
        """Build the coverage table of the whole fleet now (before take-off, not mid-mission)."""
        self.table.positions_for(self.speeds)

    def decide(self, d: Decision) -> Decision:
        w0 = time.perf_counter()
        disp = self.dispatcher
        for ev in d.events:
            try:
                disp.submit(ev)
            except EventError as exc:
                d.actions.append(Notice(f"event refused: {exc}"))
        for u, reason in d.refused:
            disp.refuse(u, reason, d.t)
        for u in d.taken:
            disp.take_away(u, d.t)
        d.actions.extend(disp.tick(d.t, d.positions, d.available))
        if d.events or d.refused or d.taken or any(not isinstance(a, StatusChange) for a in d.actions):
            d.seconds = time.perf_counter() - w0
        moved = False
        for a in d.actions:
            if isinstance(a, GoTo):
                self.goals[a.uav] = a.path.waypoints[-1]
                moved |= a.purpose == "coverage"
        if moved:
            self._coverage_messages(d)
        return d

    def _coverage_messages(self, d: Decision) -> None:
        busy = self.dispatcher.bound_uavs()
        free = [u for u in range(len(d.available)) if d.available[u] and u not in busy]
        if not free:
            return
        goals = np.array([self.goals.get(u, d.positions[u]) for u in free], dtype=float)
        names = [self.spec.names[u] for u in free]
        d.coverage = msg.Coverage(t=d.t, uavs=names, positions=np.round(goals, 3).tolist(),
                                  cost=round(self.table.cost_for(self.speeds[free]), 5), enabled=True)
        arena = self.spec.arena
        r = ranks(self.table.problem, goals[:, : arena.dim], self.speeds[free], M=min(2, len(names)))
        d.regions = Regions.from_ranks(d.t, r, arena.free_mask, arena.resolution, names)


class InlineDecisions:
    """Decisions in the caller's thread: the result is there at once (lockstep simulation)."""

    def __init__(self, spec: MakerSpec) -> None:
        self.maker = DecisionMaker(spec)
        self._result: Decision | None = None

    def warm_up(self) -> None:
        self.maker.warm_up()

    def submit(self, d: Decision) -> None:
        self._result = self.maker.decide(d)

    def poll(self) -> Decision | None:
        r, self._result = self._result, None
        return r

    def close(self) -> None:
        pass


def _serve(conn: Any, spec: MakerSpec) -> None:  # pragma: no cover - runs in the decision process
    from groundstation.loop.priority import background_process

    background_process(nice=DECISION_NICE)  # a decision sent to it must not take the loop's core from the loop
    maker = DecisionMaker(spec)
    while True:
        try:
            item = conn.recv()
        except EOFError:
            return
        if item is None:
            return
        if item == "warm_up":
            maker.warm_up()
            conn.send("ready")
            continue
        try:
            conn.send(maker.decide(item))
        except Exception as exc:  # a bug in one decision must not end the mission: say it, carry on
            log.exception("decision failed")
            item.actions = [Notice(f"group system decision failed: {exc}")]
            conn.send(item)


class ProcessDecisions:
    """Decisions in a process of their own: `submit` returns at once, `poll` gives the result
    once it is ready (None before). One decision in flight at a time."""

    def __init__(self, spec: MakerSpec) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, spec), name="group-decisions", daemon=True)
        self._proc.start()
        child.close()

    def warm_up(self, timeout: float = 600.0) -> None:
        """Build the process's coverage table now; wait until it is ready."""
        self._conn.send("warm_up")
        if not self._conn.poll(timeout) or self._conn.recv() != "ready":
            raise RuntimeError("the group system's decision process did not start")

    def submit(self, d: Decision) -> None:
        self._conn.send(d)

    def poll(self) -> Decision | None:
        if not self._conn.poll():
            return None
        r = self._conn.recv()
        return r if isinstance(r, Decision) else None

    def wait(self, timeout: float) -> Decision | None:
        return self._conn.recv() if self._conn.poll(timeout) else None

    def close(self) -> None:
        try:
            self._conn.send(None)
        except (OSError, ValueError):
            pass
        self._proc.join(timeout=5.0)
        if self._proc.is_alive():
            self._proc.terminate()
        self._conn.close()
