"""The experiment: idle placements x dispatch policies x traffic levels, over seeds.

`run_experiment` (issue 6): one seeded event stream, several idle placements, one dispatch
policy. `run_study` (issue 18): placements x dispatch policies x traffic levels (rates, or
target utilisations it calibrates) x seeds, every setting of one (traffic level, seed)
meeting the same stream, so settings are compared by paired differences over the seeds
with t confidence intervals; waiting time per class (mean, p95, max) and the longest any
event was overtaken (first time a later event got UAVs while it waited -> it got its own).

The same Poisson stream (`poisson_events`: exponential gaps, class drawn by the
scenario's relative rates, positions following each class' density) is served by the
`Dispatcher` (first come first served, the m closest free UAVs by path length) while the
idle UAVs are placed by one of four strategies:

- ``multiclass``: the report's optimal coverage for events needing m UAVs (section III,
  eq. 1), re-covered from the `CoverageTable` whenever the set of free UAVs changes;
- ``classic``: the same optimiser and re-coverage, but every event class treated as
  m = 1 (classic M = 1 Lloyd coverage [9]: each UAV covers its own Voronoi region);
- ``grid``: a static uniform lattice of the arena, each UAV returning to its own point;
- ``start``: each UAV returns to its start position (`[fleet] start`, or a default
  launch row 0.5 m from the origin corner when the scenario has none);
- ``squared`` / ``mean``: the multi-class coverage under that objective whatever the
  scenario says (``multiclass`` uses the scenario's `objective`, "squared" by default).

Dispatch policies (`POLICIES`): ``fcfs`` (the report's first come first served),
``use_busy`` (FCFS that also considers UAVs in service), ``overtake`` (later events that can
be served go first), ``sequential`` (the queue planned with sequences, dispatch/sequential.py).

Fast simulation (the choice this module makes): a kinematic, event-driven group-level
simulation. Each UAV flies its `GoTo` polyline at its constant scenario speed; there is
no quadrotor physics, controller, take-off or avoidance. Time jumps straight to the next
thing that can change the dispatcher's state: an event arrival, a UAV reaching the end
of its path, or a service finishing. Positions in between are interpolated exactly, so
waiting times carry no time-step error and a few hundred events take well under a
second of simulation per strategy (the searches in the dispatcher dominate). The
dispatcher's arrival tolerance is shrunk to 1 mm because UAVs land exactly on path ends,
and the sequential plan's wall-clock guard is moved to 1 s (SIM_DISPATCH): its evaluation
budget alone bounds it, so results do not depend on the machine's load.
`ExperimentConfig.dt` switches to the time-stepped alternative (tick every dt seconds),
the baseline the benchmark compares against: same numbers within a few dt, far slower.

Every run starts with the UAVs at the fleet start positions; the stream starts once the
slowest strategy has deployed its idle placement (`first_event`), so all strategies meet
the same events from their steady placement. The waiting time of an event is arrival ->
its m-th UAV arrives (the report's cost; `Event.waiting_time`). The dispatcher's wake-up
times (the sequential policy's planned departures and ageing deadlines) are events of the
simulation too.

Traffic as a utilisation (`utilisation_rate`): the nominal share of UAV time an event
stream keeps busy, rho = rate * sum_c w_c m_c (service + T_c) / n, where T_c is the mean
travel time of the m_c-th closest UAV from the multi-class idle placement (the coverage cost
with f(x) = x restricted to class c): each of the m UAVs of an event is taken from its
dispatch to the end of the service, about T_m + service. Queueing makes the real
utilisation differ; rho is a repeatable way to name "medium" or "heavy" traffic.
"""
from __future__ import annotations

import dataclasses
import itertools
import math
import sys
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from groundstation.core.errors import UserError
from groundstation.coverage import CoverageProblem, CoverageTable, Scenario
from groundstation.coverage.cost import cost as coverage_cost
from groundstation.coverage.density import level_weights
from groundstation.coverage.scenario import EventClass
from groundstation.dispatch import DispatchConfig, Dispatcher, EventError, GoTo, StatusChange, poisson_events
from groundstation.dispatch.events import FINAL, Event, EventState
from groundstation.dispatch.recoverage import FieldCache, assign, length_matrix
from groundstation.planning import PlannerConfig, PlanningGrid

STRATEGIES = ("multiclass", "classic", "grid", "start")          # the default placements
PLACEMENTS = STRATEGIES + ("squared", "mean")
LABELS = {"multiclass": "multi-class coverage", "classic": "classic coverage (M = 1)",
          "grid": "static uniform grid", "start": "parked at start",
          "squared": "multi-class coverage, E[T^2]", "mean": "multi-class coverage, E[T]"}
POLICIES = ("fcfs", "use_busy", "overtake", "sequential")
# UAVs land exactly on their path ends; the sequential plan's wall-clock guard is set far
# out, so a loaded machine cannot cut a plan short: a simulated study is deterministic
SIM_DISPATCH = DispatchConfig(arrive_tolerance=1e-3, plan_budget=1.0)
POLICY_LABELS = {"fcfs": "FCFS", "use_busy": "FCFS + use_busy", "overtake": "overtake",
                 "sequential": "sequential"}
MAX_TABLE = 64          # speed multisets precomputed up front at most (others on first use)


@dataclass(frozen=True)
class ExperimentConfig:
    """Stream and simulation settings (events, s, events/s)."""

    events: int
    seed: int = 0
    rate: float = 0.05                     # events per second
    service: float = 3.0                   # s each event keeps its UAVs (mean if exponential)
    service_dist: Literal["fixed", "exponential"] = "fixed"
    strategies: tuple[str, ...] = STRATEGIES
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    dispatch: DispatchConfig = field(default_factory=lambda: SIM_DISPATCH)
    coverage_restarts: int | None = None   # coverage optimiser starts (None: its default)
    coverage_seed: int = 0
    dt: float | None = None                # None: event-driven; else a fixed time step (s), the baseline

    def validate(self) -> None:
        if self.dt is not None and not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt: must be a positive time step in s, got {self.dt!r}")
        if isinstance(self.events, bool) or not isinstance(self.events, int) or self.events < 1:
            raise ValueError(f"events: must be a positive integer, got {self.events!r}")
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"rate: must be a positive number of events per second, got {self.rate!r}")
        if not (math.isfinite(self.service) and self.service >= 0):
            raise ValueError(f"service: must be a finite number of seconds >= 0, got {self.service!r}")
        if self.service_dist not in ("fixed", "exponential"):
            raise ValueError(f"service_dist: must be 'fixed' or 'exponential', got {self.service_dist!r}")
        bad = [s for s in self.strategies if s not in PLACEMENTS]
        if bad or not self.strategies or len(set(self.strategies)) != len(self.strategies):
            raise ValueError(f"strategies: choose distinct ones among {', '.join(PLACEMENTS)}, "
                             f"got {list(self.strategies)}")
        self.dispatch.validate()


def dispatch_for(policy: str, base: DispatchConfig) -> DispatchConfig:
    """The dispatch settings of a named policy (POLICIES) on top of `base`."""
    if policy == "fcfs":
        return dataclasses.replace(base, policy="fcfs", use_busy=False, allow_overtake=False)
    if policy == "use_busy":
        return dataclasses.replace(base, policy="fcfs", use_busy=True, allow_overtake=False)
    if policy == "overtake":
        return dataclasses.replace(base, policy="overtake", use_busy=False, allow_overtake=False)
    if policy == "sequential":
        return dataclasses.replace(base, policy="sequential", use_busy=False, allow_overtake=False)
    raise ValueError(f"policies: choose among {', '.join(POLICIES)}, got {policy!r}")


def policy_name(d: DispatchConfig) -> str:
    """The POLICIES name of dispatch settings (overtake with use_busy counts as overtake)."""
    if d.mode == "fcfs":
        return "use_busy" if d.use_busy else "fcfs"
    return d.mode


# ---- placements (pure) ------------------------------------------------------------------
def lattice(size, n: int) -> np.ndarray:
    """(n, dim) points of a uniform lattice of the box [0, size]: lines of c0 points along
    axis 0 (the last line respaced if shorter), lines on a lattice of the other axes.
    Counts: fewest empty slots among the lattices whose cells are at most twice as
    elongated as the squarest one (e.g. 2 x 2 for 4 UAVs in 6 x 4 m, 2 + 1 for 3 in a square)."""
    size = np.asarray(size, float)
    dim = len(size)
    cands = []
    for c0 in range(1, n + 1):
        lines = -(-n // c0)
        rest = [c for c in itertools.product(range(1, lines + 1), repeat=dim - 1) if math.prod(c) == lines]
        for r in rest:
            counts = np.array((c0, *r))
            edge = size / counts
            cands.append((float(edge.max() / edge.min()), c0 * lines - n, tuple(counts)))
    best = min(c[0] for c in cands)
    ok = [c for c in cands if c[0] <= 2 * best + 1e-12]
    chosen = min(ok, key=lambda c: (c[1], c[0], -c[2][0]))[2]
    c0, others = chosen[0], chosen[1:]
    pts = []
    for j, idx in enumerate(itertools.product(*[range(c) for c in others[::-1]])):
        idx = idx[::-1]
        k = min(c0, n - j * c0)  # points on this line
        if k <= 0:
            break
        tail = [(i + 0.5) * size[a + 1] / others[a] for a, i in enumerate(idx)]
        pts += [[(i + 0.5) * size[0] / k, *tail] for i in range(k)]
    return np.array(pts[:n], float).reshape(n, dim)


def default_start(size, n: int, spacing: float = 0.5) -> np.ndarray:
    """A launch row from the origin corner: 0.5 m from the walls, `spacing` apart along
    axis 0, further rows behind it when the arena is too narrow."""
    size = np.asarray(size, float)
    per_row = max(1, int((size[0] - 2 * spacing) // spacing) + 1)
    i = np.arange(n)
    p = np.full((n, len(size)), spacing)
    p[:, 0] += spacing * (i % per_row)
    p[:, 1] += spacing * (i // per_row)
    return np.minimum(p, size - 1e-3)


def clear_points(grid: PlanningGrid, points) -> np.ndarray:
    """Points (k, 3) where a UAV can hover: each unusable point moved to the nearest free
    planning cell centre (2-D arenas get the flight altitude)."""
    pts = np.atleast_2d(np.asarray(points, float))[:, :grid.dim].copy()
    ok = grid.point_clear(pts) & grid.cell_free(pts)
    for i in np.flatnonzero(~ok):
        cell = grid.nearest_free(pts[i], float(np.linalg.norm(grid.arena.size)))
        if cell is None:
            raise UserError("the arena has no free cell where a UAV can hover")
        pts[i] = grid.centres_of_flat(cell)
    if grid.dim == 2:
        pts = np.column_stack([pts, np.full(len(pts), grid.config.altitude)])
    return pts


def classic_scenario(scenario: Scenario) -> Scenario:
    """The scenario with every event class treated as needing one UAV (M = 1)."""
    return dataclasses.replace(scenario, events=[dataclasses.replace(e, m=1) for e in scenario.events])


# ---- the fast simulation ----------------------------------------------------------------
class Kinematics:
    """UAVs flying polylines at constant speed, positions interpolated exactly (vectorised)."""

    def __init__(self, positions: np.ndarray, speeds: np.ndarray):
        self.pos = np.array(positions, float)
        self.speeds = np.asarray(speeds, float)
        n = len(self.pos)
        self.wp = np.repeat(self.pos[:, None, :], 2, axis=1)   # (n, K, 3) padded polylines
        self.cum = np.zeros((n, 2))                              # (n, K) arc length at each vertex
        self.t0 = np.zeros(n)
        self.length = np.zeros(n)
        self.done = np.zeros(n)                                  # arc length flown on the current path
        self.moving = np.zeros(n, bool)
        self.flown = np.zeros(n)

    def fly(self, u: int, waypoints: np.ndarray, t: float) -> None:
        """UAV u leaves its current position at time t along `waypoints`."""
        pts = np.vstack([self.pos[u][None], np.asarray(waypoints, float)])
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        K = max(self.wp.shape[1], len(pts))
        if K > self.wp.shape[1]:
            extra = K - self.wp.shape[1]
            self.wp = np.concatenate([self.wp, np.repeat(self.wp[:, -1:], extra, axis=1)], axis=1)
            self.cum = np.concatenate([self.cum, np.repeat(self.cum[:, -1:], extra, axis=1)], axis=1)
        self.wp[u, :len(pts)], self.wp[u, len(pts):] = pts, pts[-1]
        self.cum[u, :len(pts)], self.cum[u, len(pts):] = cum, cum[-1]
        self.t0[u], self.length[u], self.done[u] = t, cum[-1], 0.0
        self.moving[u] = cum[-1] > 0

    def end_times(self) -> np.ndarray:
        return np.where(self.moving, self.t0 + self.length / self.speeds, np.inf)

    def advance(self, t: float) -> None:
        """Move every flying UAV to where it is at time t."""
        if not self.moving.any():
            return
        s = np.clip(self.speeds * (t - self.t0), 0.0, self.length)
        finished = self.moving & (t >= self.end_times() - 1e-9)
        s[finished] = self.length[finished]
        K = self.wp.shape[1]
        k = np.clip((self.cum < s[:, None]).sum(axis=1) - 1, 0, K - 2)
        r = np.arange(len(s))
        a, b = self.cum[r, k], self.cum[r, k + 1]
        frac = np.where(b > a, (s - a) / np.where(b > a, b - a, 1.0), 1.0)
        p = self.wp[r, k] + frac[:, None] * (self.wp[r, k + 1] - self.wp[r, k])
        p[finished] = self.wp[finished, -1]
        mv = self.moving
        self.pos[mv] = p[mv]
        self.flown[mv] += s[mv] - self.done[mv]
        self.done[mv] = s[mv]
        self.moving &= ~finished


@dataclass
class StrategyResult:
    """One strategy's outcome. Times in s, distances in m, `idle_cost` J (s^2) of its
    placement with all n UAVs idle, under the scenario's multi-class cost (FORMAT.md)."""

    name: str
    label: str
    served: int
    failed: int
    queued: int                  # events that had to wait in the queue for free UAVs
    waiting: np.ndarray          # waiting time of each served event, stream order
    by_m: dict[int, float]       # mean waiting time per class m
    flown: float
    idle_cost: float
    deploy_time: float
    reasons: list[str] = field(default_factory=list)

    @property
    def mean(self) -> float:
        return float(self.waiting.mean()) if len(self.waiting) else math.nan

    @property
    def p95(self) -> float:
        return float(np.percentile(self.waiting, 95)) if len(self.waiting) else math.nan

    def to_dict(self) -> dict:
        fin = lambda x: x if math.isfinite(x) else None  # noqa: E731  (JSON has no NaN)
        return {"name": self.name, "label": self.label, "served": self.served, "failed": self.failed,
                "queued": self.queued, "mean_wait": fin(self.mean), "p95_wait": fin(self.p95),
                "max_wait": float(self.waiting.max()) if len(self.waiting) else None,
                "mean_wait_by_m": {str(m): v for m, v in sorted(self.by_m.items())},
                "flown": self.flown, "idle_cost": self.idle_cost, "deploy_time": self.deploy_time,
                "failures": self.reasons}


class Simulation:
    """One strategy: dispatcher + kinematics, deployed at t = 0."""

    def __init__(self, name, grid, speeds, dispatch: DispatchConfig, start3, coverage=None, home=None,
                 fields: FieldCache | None = None):
        self.name = name
        self.d = Dispatcher(grid, speeds, dispatch, coverage=coverage, home=home, field_cache=fields)
        self.kin = Kinematics(start3, speeds)
        self.avail = np.ones(len(speeds), bool)
        self.ends: dict[str, float] = {}
        self.refused: list[str] = []
        self._apply(self.d.tick(0.0, self.kin.pos, self.avail), 0.0)
        self.deploy_time = float(np.max(np.where(self.kin.moving, self.kin.end_times(), 0.0)))

    def _apply(self, actions, t: float) -> None:
        for a in actions:
            if isinstance(a, GoTo):
                self.kin.fly(a.uav, a.path.waypoints, t)
            elif isinstance(a, StatusChange):
                ev = a.event
                if ev.status is EventState.IN_SERVICE:
                    assert ev.service_start is not None  # in service: it has started
                    self.ends[ev.id] = ev.service_start + ev.service_time
                elif ev.status in FINAL:
                    self.ends.pop(ev.id, None)

    def serve(self, stream: list[Event], dt: float | None = None) -> None:
        """Event-driven loop (or steps of `dt`) until nothing is left to happen."""
        i, t, k = 0, 0.0, 0
        limit = 100 * (len(stream) + 1) * (self.d.n + 1)
        if dt is not None:
            horizon = (stream[-1].arrival_time if stream else 0.0) + sum(e.service_time for e in stream) + 1e4
            limit += int(horizon / dt)
        for _ in range(limit):
            wake = self.d.next_wake()
            nxt = min(stream[i].arrival_time if i < len(stream) else math.inf,
                      float(self.kin.end_times().min()), min(self.ends.values(), default=math.inf),
                      math.inf if wake is None else wake)
            if not math.isfinite(nxt):
                return
            if dt is None:
                t = max(t, nxt)
            else:
                k += 1
                t = k * dt
            self.kin.advance(t)
            while i < len(stream) and stream[i].arrival_time <= t:
                try:
                    self.d.submit(stream[i])
                except EventError as exc:
                    self.refused.append(str(exc))
                i += 1
            self._apply(self.d.tick(t, self.kin.pos, self.avail), t)
        raise RuntimeError(f"experiment {self.name}: the simulation did not settle after {limit} steps")

    def result(self, stream: list[Event], idle_cost: float, dt: float | None = None) -> StrategyResult:
        evs = self.d.events
        done = [evs[e.id] for e in stream if e.id in evs and evs[e.id].status is EventState.DONE]
        wait = np.array([e.waiting_time for e in done], float)
        ms = np.array([e.m for e in done], int)
        by_m = {int(m): float(wait[ms == m].mean()) for m in np.unique(ms)}
        reasons = self.refused + [f"{e.id}: {evs[e.id].reason or evs[e.id].status.value}" for e in stream
                                  if e.id in evs and evs[e.id].status is not EventState.DONE]
        queued = sum(1 for e in done  # a done event was assigned; dt: the next step
                     if e.assigned_time is not None and e.assigned_time > e.arrival_time + (dt or 1e-9))
        return StrategyResult(self.name, LABELS[self.name], len(done), len(stream) - len(done), queued, wait,
                              by_m, float(self.kin.flown.sum()), idle_cost, self.deploy_time, reasons)


@dataclass
class ExperimentResult:
    """All strategies on one stream; `notes` explain the outcome (winner, failures, setup)."""

    scenario: str
    config: ExperimentConfig
    first_event: float
    results: list[StrategyResult]
    notes: list[str]
    stream: list[Event] = field(default_factory=list)     # the events as generated (not in to_dict)

    def best(self) -> StrategyResult:
        """Lowest mean waiting time (first listed wins a tie)."""
        return min(self.results, key=lambda r: (np.nan_to_num(r.mean, nan=math.inf), PLACEMENTS.index(r.name)))

    def to_dict(self) -> dict:
        c = self.config
        return {"scenario": self.scenario, "events": c.events, "seed": c.seed, "rate": c.rate,
                "service": c.service, "service_dist": c.service_dist, "first_event": self.first_event,
                "strategies": [r.to_dict() for r in self.results], "best": self.best().name, "notes": self.notes}


def _table(scenario: Scenario, restarts: int | None, seed: int, cache_dir, progress: bool) -> CoverageTable:
    table = CoverageTable(scenario, restarts=restarts, seed=seed, cache_dir=cache_dir, progress=progress)
    keys = table.sub_multisets()
    table.build(keys if len(keys) <= MAX_TABLE else [k for k in keys if len(k) == scenario.fleet.n])
    return table


def grid_homes(grid: PlanningGrid, start3: np.ndarray, speeds: np.ndarray) -> np.ndarray:
    """The uniform lattice points (cleared of obstacles), one per UAV, assigned to the UAVs
    by minimum total travel time from their starts (Hungarian, path lengths / speed)."""
    pts = clear_points(grid, lattice(grid.arena.size, len(start3)))
    C, _, _ = length_matrix(grid, start3, pts, grid.inflation + grid.res)
    return pts[assign(C / speeds[:, None])]


@dataclass
class Setup:
    """What every run of one scenario shares: grid, start, placements, the cost problem."""

    grid: PlanningGrid
    start3: np.ndarray
    coverage: dict[str, CoverageTable]     # placements that re-cover from a table
    homes: dict[str, np.ndarray]           # placements with fixed home points
    idle: dict[str, np.ndarray]            # (n, dim) idle placement of each
    problem: CoverageProblem               # the scenario's multi-class cost (its objective)
    notes: list[str]
    fields: FieldCache = field(default_factory=lambda: FieldCache(256))   # shared by the runs' re-coverage


def placement_scenario(scenario: Scenario, name: str) -> Scenario:
    """The scenario whose coverage table a coverage placement uses."""
    if name == "classic":
        return classic_scenario(scenario)
    if name == "squared":
        return dataclasses.replace(scenario, objective="squared")
    if name == "mean":
        return dataclasses.replace(scenario, objective="mean")
    return scenario


def prepare(scenario: Scenario, placements, planner: PlannerConfig, separation: float,
            restarts: int | None, seed: int, cache_dir, progress: bool) -> Setup:
    """Grid, start positions and the idle placements (coverage tables built or loaded)."""
    grid = PlanningGrid(scenario.arena, planner)      # PlanningError (a UserError) for 1-D arenas
    speeds = scenario.fleet.speeds
    n, dim = len(speeds), scenario.arena.dim
    notes = [f"planner: obstacles inflated by {grid.inflation:.2f} m, {grid.config.wall_clearance:.2f} m from the "
             f"walls; separation of UAVs sharing a point {separation:.2f} m"]
    if scenario.fleet.start is None:
        raw = default_start(scenario.arena.size, n)
        notes.append("the scenario has no [fleet] start: UAVs start on a launch row at "
                     + ", ".join("(" + ", ".join(f"{v:.2f}" for v in p) + ")" for p in raw))
    else:
        raw = np.asarray(scenario.fleet.start, float)
    start3 = clear_points(grid, raw)
    tables: dict[str, CoverageTable] = {}
    by_key: dict[str, CoverageTable] = {}
    homes: dict[str, np.ndarray] = {}
    idle: dict[str, np.ndarray] = {}
    for s in placements:
        if s in ("grid", "start"):
            homes[s] = grid_homes(grid, start3, speeds) if s == "grid" else start3
            idle[s] = homes[s][:, :dim]
            continue
        sc = placement_scenario(scenario, s)
        probe = CoverageTable(sc, restarts=restarts, seed=seed, cache_dir=cache_dir, progress=False,
                              precompute=False)
        if probe.key not in by_key:      # "multiclass" and its objective's name share one table
            by_key[probe.key] = _table(sc, restarts, seed, cache_dir, progress)
        tables[s] = by_key[probe.key]
        idle[s] = tables[s].positions_for(speeds)
    mc = next((tables[s] for s in placements if s == "multiclass"), None)
    problem = mc.problem if mc is not None else CoverageProblem.from_scenario(scenario)
    return Setup(grid, start3, tables, homes, idle, problem, notes)


def _run_for(setup: Setup, placement: str, speeds: np.ndarray, dispatch: DispatchConfig) -> Simulation:
    if placement in setup.coverage:
        return Simulation(placement, setup.grid, speeds, dispatch, setup.start3,
                    coverage=setup.coverage[placement].positions_for, fields=setup.fields)
    return Simulation(placement, setup.grid, speeds, dispatch, setup.start3, home=setup.homes[placement],
                fields=setup.fields)


def run_experiment(scenario: Scenario, config: ExperimentConfig, *, name: str = "scenario",
                   cache_dir=None, progress: bool = False) -> ExperimentResult:
    """Serve one seeded Poisson stream under each placement strategy (module docstring).
    Deterministic for a given scenario and config. Bad settings -> UserError."""
    try:
        config.validate()
    except ValueError as exc:
        raise UserError(f"experiment: {exc}") from None
    setup = prepare(scenario, config.strategies, config.planner, config.dispatch.separation.distance,
                    config.coverage_restarts, config.coverage_seed, cache_dir, progress)
    speeds = scenario.fleet.speeds
    runs = [_run_for(setup, s, speeds, config.dispatch) for s in config.strategies]
    first = math.ceil(10 * max(r.deploy_time for r in runs)) / 10
    stream = poisson_events(scenario.arena, scenario.events, config.rate, seed=config.seed, count=config.events,
                            start=first, service_time=config.service, service=config.service_dist)
    results = []
    for r in runs:
        r.serve(stream, config.dt)
        results.append(r.result(stream, coverage_cost(setup.problem, setup.idle[r.name], speeds), config.dt))
    notes = list(setup.notes)
    out = ExperimentResult(name, config, first, results, notes, stream)
    notes.extend(explain(out))
    return out


def explain(res: ExperimentResult) -> list[str]:
    """Notes on the outcome: who won, and, when multi-class coverage did not, why."""
    notes = [f"stream: {res.config.events} events, Poisson rate {res.config.rate:g}/s, service "
             f"{res.config.service:g} s ({res.config.service_dist}), seed {res.config.seed}; first event at "
             f"t = {res.first_event:g} s, after every placement was deployed"]
    for r in res.results:
        if r.failed:
            notes.append(f"{r.label}: {r.failed} events not served ({'; '.join(r.reasons[:3])})")
    by = {r.name: r for r in res.results}
    if "multiclass" not in by or len(by) < 2:
        return notes
    mc, best = by["multiclass"], res.best()
    others = [r for r in res.results if r.name != "multiclass"]
    runner = min(others, key=lambda r: np.nan_to_num(r.mean, nan=math.inf))
    if best.name == "multiclass":
        gain = 100 * (1 - mc.mean / runner.mean) if runner.mean > 0 else 0.0
        notes.append(f"multi-class coverage has the lowest mean waiting time: {mc.mean:.3f} s, "
                     f"{gain:.1f} % below the next best ({runner.label}, {runner.mean:.3f} s)")
        return notes
    why = [f"{best.label} waited {best.mean:.3f} s on average against {mc.mean:.3f} s"]
    if best.idle_cost < mc.idle_cost:
        why.append(f"its idle placement has the lower expected cost J ({best.idle_cost:.4g} vs "
                   f"{mc.idle_cost:.4g} s^2): the coverage optimiser missed a better optimum")
    else:
        why.append(f"although J of its idle placement is higher ({best.idle_cost:.4g} vs {mc.idle_cost:.4g} "
                   "s^2): J is the expected squared wait with all UAVs idle at their places, while the mean "
                   "wait is linear in time and also counts events met by a partly busy or moving fleet")
    if best.queued != mc.queued:
        why.append(f"events that queued for UAVs: {best.queued} vs {mc.queued}")
    for m in sorted(set(mc.by_m) & set(best.by_m)):
        why.append(f"m = {m}: {best.by_m[m]:.3f} vs {mc.by_m[m]:.3f} s")
    notes.append("multi-class coverage did NOT win: " + "; ".join(why))
    return notes



# ---- the study: placements x policies x traffic levels x seeds ----------------------------
def class_travel(problem: CoverageProblem, positions: np.ndarray, speeds: np.ndarray) -> dict[int, float]:
    """Mean travel time (s) of the m-th closest UAV for each event class m from `positions`:
    the coverage cost with f(x) = x (eq. 1) restricted to that class' density (classes
    sharing an m pooled with their rates)."""
    out = {}
    base = problem.with_objective("mean")
    events = [e for e in problem.events if isinstance(e, EventClass)]
    for m in sorted({e.m for e in events}):
        same = [e for e in events if e.m == m]
        levels, W = level_weights(problem.points, same, len(speeds))
        out[m] = coverage_cost(dataclasses.replace(base, levels=tuple(levels), weights=W), positions, speeds)
    return out


def utilisation_rate(rho: float, n: int, shares: dict[int, float], service: float, travel: dict[int, float]) -> float:
    """Events per second giving the nominal utilisation rho (module doc):
    rho * n / sum_m w_m m (service + T_m), `shares` w_m the classes' shares of the events."""
    per_event = sum(w * m * (service + travel[m]) for m, w in shares.items())
    return rho * n / per_event


def class_shares(scenario: Scenario) -> dict[int, float]:
    """Share of the events needing m UAVs, per m (the scenario's relative rates)."""
    total = sum(e.rate for e in scenario.events)
    out: dict[int, float] = {}
    for e in scenario.events:
        out[e.m] = out.get(e.m, 0.0) + e.rate / total
    return out


def t_interval(x: np.ndarray, confidence: float = 0.95) -> tuple[float, float, float]:
    """Mean and two-sided t confidence interval of the mean of the samples x (nan bounds
    for fewer than two samples)."""
    from scipy.stats import t as student

    x = np.asarray(x, float)
    mean = float(x.mean()) if len(x) else math.nan
    if len(x) < 2:
        return mean, math.nan, math.nan
    half = float(student.ppf(0.5 + confidence / 2, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x)))
    return mean, mean - half, mean + half


def class_stats(waits: np.ndarray, ms: np.ndarray) -> dict[int, dict[str, float]]:
    """Per class m: count, mean, p95 and max of the waiting times."""
    out = {}
    for m in sorted({int(v) for v in ms}):
        w = waits[ms == m]
        out[m] = {"count": int(len(w)), "mean": float(w.mean()), "p95": float(np.percentile(w, 95)),
                  "max": float(w.max())}
    return out


@dataclass(frozen=True)
class StudyConfig:
    """Settings of a study: every placement x policy x traffic level, each run on `events`
    events of the level's stream for every seed. Traffic: `rates` (events/s) or
    `utilisations` (nominal, calibrated: module doc), not both. `baseline`: the policy the
    others are compared with (default: fcfs if studied, else the first)."""

    events: int
    seeds: tuple[int, ...] = (0,)
    rates: tuple[float, ...] = ()
    utilisations: tuple[float, ...] = ()
    placements: tuple[str, ...] = ("multiclass",)
    policies: tuple[str, ...] = ("fcfs",)
    baseline: str | None = None
    service: float = 3.0
    service_dist: Literal["fixed", "exponential"] = "fixed"
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    dispatch: DispatchConfig = field(default_factory=lambda: SIM_DISPATCH)
    coverage_restarts: int | None = None
    coverage_seed: int = 0
    confidence: float = 0.95

    def validate(self) -> None:
        if isinstance(self.events, bool) or not isinstance(self.events, int) or self.events < 1:
            raise ValueError(f"events: must be a positive integer, got {self.events!r}")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds: need one or more distinct seeds, got {list(self.seeds)}")
        if bool(self.rates) == bool(self.utilisations):
            raise ValueError("traffic: give rates or utilisations (one of them)")
        for r in self.rates:
            if not (math.isfinite(r) and r > 0):
                raise ValueError(f"rates: must be positive numbers of events per second, got {r!r}")
        for u in self.utilisations:
            if not (math.isfinite(u) and 0 < u <= 2):
                raise ValueError(f"utilisations: must be within (0, 2], got {u!r}")
        bad = [s for s in self.placements if s not in PLACEMENTS]
        if bad or not self.placements or len(set(self.placements)) != len(self.placements):
            raise ValueError(f"placements: choose distinct ones among {', '.join(PLACEMENTS)}, "
                             f"got {list(self.placements)}")
        bad = [s for s in self.policies if s not in POLICIES]
        if bad or not self.policies or len(set(self.policies)) != len(self.policies):
            raise ValueError(f"policies: choose distinct ones among {', '.join(POLICIES)}, got {list(self.policies)}")
        if self.baseline is not None and self.baseline not in self.policies:
            raise ValueError(f"baseline: {self.baseline!r} is not among the policies studied")
        if not (math.isfinite(self.service) and self.service >= 0):
            raise ValueError(f"service: must be a finite number of seconds >= 0, got {self.service!r}")
        if self.service_dist not in ("fixed", "exponential"):
            raise ValueError(f"service_dist: must be 'fixed' or 'exponential', got {self.service_dist!r}")
        if not 0 < self.confidence < 1:
            raise ValueError(f"confidence: must be within (0, 1), got {self.confidence}")
        self.dispatch.validate()

    @property
    def reference(self) -> str:
        return self.baseline or ("fcfs" if "fcfs" in self.policies else self.policies[0])


@dataclass
class RunRecord:
    """One run: a placement and a policy on one seed's stream. Per served event (stream
    order): waiting time, class m and overtaken time (0 if never overtaken)."""

    seed: int
    waits: np.ndarray
    ms: np.ndarray
    overtaken: np.ndarray
    served: int
    failed: int
    plan_seconds: np.ndarray          # sequential: wall time of each plan (empty otherwise)
    seconds: float                    # CPU time of the run

    @property
    def mean(self) -> float:
        return float(self.waits.mean()) if len(self.waits) else math.nan


@dataclass
class Setting:
    """One placement x policy at one traffic level, over the seeds."""

    placement: str
    policy: str
    level: int
    runs: list[RunRecord]

    def pooled(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (np.concatenate([r.waits for r in self.runs]), np.concatenate([r.ms for r in self.runs]),
                np.concatenate([r.overtaken for r in self.runs]))

    @property
    def means(self) -> np.ndarray:
        return np.array([r.mean for r in self.runs])


@dataclass
class StudyResult:
    """Every setting of a study; `rates[k]` / `utilisations[k]` describe traffic level k
    (the utilisation nominal, module doc); `travel` the per-class mean travel time used."""

    scenario: str
    config: StudyConfig
    rates: list[float]
    utilisations: list[float]
    travel: dict[int, float]
    first_event: float
    settings: list[Setting]
    notes: list[str]
    seconds: float = 0.0

    def setting(self, placement: str, policy: str, level: int) -> Setting:
        return next(s for s in self.settings if (s.placement, s.policy, s.level) == (placement, policy, level))

    def summary(self, s: Setting) -> dict:
        """Everything reported of one setting (JSON-ready; None where undefined)."""
        c = self.config
        fin = lambda x: x if x is not None and math.isfinite(x) else None  # noqa: E731  (JSON has no NaN)
        waits, ms, over = s.pooled()
        mean, lo, hi = t_interval(s.means, c.confidence)
        k = int(np.argmax(over)) if len(over) else -1
        out = {"placement": s.placement, "policy": s.policy, "rate": self.rates[s.level],
               "utilisation": self.utilisations[s.level],
               "served": sum(r.served for r in s.runs), "failed": sum(r.failed for r in s.runs),
               "mean_wait": fin(mean), "mean_wait_ci": [fin(lo), fin(hi)],
               "p95_wait": fin(float(np.percentile(waits, 95))) if len(waits) else None,
               "max_wait": fin(float(waits.max())) if len(waits) else None,
               "by_class": {str(m): v for m, v in class_stats(waits, ms).items()},
               "max_overtaken": float(over.max()) if len(over) else 0.0,
               "max_overtaken_m": int(ms[k]) if k >= 0 and over[k] > 0 else None,
               "per_seed": [{"seed": r.seed, "mean_wait": fin(r.mean), "served": r.served} for r in s.runs],
               "seconds": sum(r.seconds for r in s.runs)}
        plans = np.concatenate([r.plan_seconds for r in s.runs])
        if len(plans):
            out["plan_ms"] = {"median": 1e3 * float(np.median(plans)), "p99": 1e3 * float(np.percentile(plans, 99)),
                              "max": 1e3 * float(plans.max()), "count": int(len(plans))}
        ref = self.setting(s.placement, c.reference, s.level)
        if ref is not s:
            d, dlo, dhi = t_interval(s.means - ref.means, c.confidence)
            rw, rms, _ = ref.pooled()
            base = float(ref.means.mean())
            out["vs_baseline"] = {
                "policy": c.reference, "diff": fin(d), "ci": [fin(dlo), fin(dhi)],
                "relative": fin(100 * d / base) if base > 0 else None,
                "p95_by_class": {str(m): {"this": v["p95"], "baseline": b["p95"]}
                                 for (m, v), b in zip(class_stats(waits, ms).items(), class_stats(rw, rms).values())}}
        return out

    def to_dict(self) -> dict:
        c = self.config
        return {"scenario": self.scenario, "events": c.events, "seeds": list(c.seeds), "service": c.service,
                "service_dist": c.service_dist, "placements": list(c.placements), "policies": list(c.policies),
                "baseline": c.reference, "confidence": c.confidence, "first_event": self.first_event,
                "travel": {str(m): v for m, v in self.travel.items()},
                "levels": [{"rate": r, "utilisation": u,
                            "settings": [self.summary(s) for s in self.settings if s.level == k]}
                           for k, (r, u) in enumerate(zip(self.rates, self.utilisations))],
                "notes": self.notes}


def _record(run: Simulation, stream: list[Event], seed: int, seconds: float) -> RunRecord:
    evs = run.d.events
    done = [evs[e.id] for e in stream if e.id in evs and evs[e.id].status is EventState.DONE]
    over = [float(e.assigned_time - run.d.overtaken[e.id]) if e.id in run.d.overtaken and e.assigned_time is not None
            else 0.0 for e in done]
    return RunRecord(seed, np.array([e.waiting_time for e in done], float), np.array([e.m for e in done], np.int64),
                     np.maximum(np.array(over, float), 0.0), len(done), len(stream) - len(done),
                     np.array(run.d.plan_seconds, float), seconds)


def run_study(scenario: Scenario, config: StudyConfig, *, name: str = "scenario", cache_dir=None,
              progress: bool = False) -> StudyResult:
    """Run every setting of the study (StudyConfig) on the same streams: deterministic for a
    scenario and config (the sequential policy's wall-clock guard aside, see dispatch/sequential.py).
    Bad settings -> UserError."""
    import time

    from tqdm import tqdm

    t_start = time.perf_counter()
    try:
        config.validate()
    except ValueError as exc:
        raise UserError(f"experiment: {exc}") from None
    setup = prepare(scenario, config.placements, config.planner, config.dispatch.separation.distance,
                    config.coverage_restarts, config.coverage_seed, cache_dir, progress)
    speeds = scenario.fleet.speeds
    n = len(speeds)
    shares = class_shares(scenario)
    ref_placement = next((p for p in config.placements if p in setup.coverage), None)
    if ref_placement is not None:
        ref_pos = setup.idle[ref_placement]
    else:
        ref_table = _table(scenario, config.coverage_restarts, config.coverage_seed, cache_dir, progress)
        ref_pos = ref_table.positions_for(speeds)
    travel = class_travel(setup.problem, ref_pos, speeds)
    if config.rates:
        rates = [float(r) for r in config.rates]
        utils = [r * sum(w * m * (config.service + travel[m]) for m, w in shares.items()) / n for r in rates]
    else:
        utils = [float(u) for u in config.utilisations]
        rates = [utilisation_rate(u, n, shares, config.service, travel) for u in utils]
    dispatches = {p: dispatch_for(p, config.dispatch) for p in config.policies}
    probe = [_run_for(setup, p, speeds, config.dispatch) for p in config.placements]
    first = math.ceil(10 * max(r.deploy_time for r in probe)) / 10
    notes = list(setup.notes)
    notes.append("traffic: " + "; ".join(f"rate {r:.4g}/s = nominal utilisation {u:.2f}" for r, u in zip(rates, utils))
                 + " (per-class mean travel from the " + (ref_placement or "multiclass") + " placement: "
                 + ", ".join(f"m = {m}: {v:.2f} s" for m, v in travel.items()) + ")")
    settings = {(p, q, k): Setting(p, q, k, []) for k in range(len(rates))
                for p in config.placements for q in config.policies}
    total = len(rates) * len(config.seeds) * len(config.placements) * len(config.policies)
    bar = tqdm(total=total, desc="experiment", unit="run", file=sys.stderr, disable=not progress, leave=False)
    for k, rate in enumerate(rates):
        for seed in config.seeds:
            stream = poisson_events(scenario.arena, scenario.events, rate, seed=seed, count=config.events,
                                    start=first, service_time=config.service, service=config.service_dist)
            for p in config.placements:
                for q in config.policies:
                    c0 = time.process_time()
                    run = _run_for(setup, p, speeds, dispatches[q])
                    run.serve(stream)
                    settings[(p, q, k)].runs.append(_record(run, stream, seed, time.process_time() - c0))
                    bar.update(1)
    bar.close()
    res = StudyResult(name, config, rates, utils, travel, first, list(settings.values()), notes)
    res.notes.extend(study_notes(res))
    res.seconds = time.perf_counter() - t_start
    return res


def study_notes(res: StudyResult) -> list[str]:
    """The best setting per traffic level, and what the baseline comparison says."""
    notes = []
    c = res.config
    for k, rate in enumerate(res.rates):
        here = [s for s in res.settings if s.level == k]
        best = min(here, key=lambda s: float(np.nan_to_num(s.means.mean(), nan=math.inf)))
        text = (f"rate {rate:.4g}/s: lowest mean wait {best.means.mean():.3f} s with "
                f"{LABELS[best.placement]} + {POLICY_LABELS[best.policy]}")
        ref = res.setting(best.placement, c.reference, k)
        if ref is not best and len(c.seeds) > 1:
            d, lo, hi = t_interval(best.means - ref.means, c.confidence)
            sure = "significant" if hi < 0 else "not significant"
            text += (f", {d:+.3f} s against {POLICY_LABELS[c.reference]} ({100 * c.confidence:.0f} % CI "
                     f"{lo:+.3f} .. {hi:+.3f} s over {len(c.seeds)} seeds: {sure})")
        notes.append(text)
        failed = sum(r.failed for s in here for r in s.runs)
        if failed:
            notes.append(f"rate {rate:.4g}/s: {failed} events not served over all settings and seeds")
    return notes
