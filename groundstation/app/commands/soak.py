"""`groundstation soak --drones 10 --events 10000`: a long simulated run with random faults.

Events (a position to reach and serve for `service` s) arrive as a seeded Poisson stream and
are served first come, first served by the nearest free UAV; random faults (mocap dropout,
packet and link loss, battery drop, gusts, a few motor failures) hit flying drones all the
way through, the failsafes react, the work of a drone taken away is handed to another one
(`SafetyHooks.on_drone_unavailable`), and drones that can fly again are relaunched (the
crew swaps batteries and resets stopped drones; crashed ones stay out). The run ends when
every event is served or failed with a reason. Printed: events served / failed (reasons),
faults injected and handled, min separation, memory growth, crashes, collisions.
"""
from __future__ import annotations

import argparse
import logging
import math
import os
import re
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import cast

import numpy as np

from groundstation.app.config import StationConfig
from groundstation.bus import messages as msg
from groundstation.core import schema
from groundstation.core.errors import UserError
from groundstation.loop.statemachine import AIRBORNE, State, TransitionError
from groundstation.safety import SafetyConfig, hooks_of, install_failsafes

log = logging.getLogger(__name__)

NAME = "soak"
HELP = "long simulated run with random faults: every event served or failed with a reason"

# alert kinds that count as the reaction to each fault kind (fleet or failsafe alerts)
REACTIONS = {"mocap_dropout": ("mocap_lost",), "link_loss": ("link_lost", "link_report"),
             "battery_drop": ("battery_low", "battery_critical"), "motor_failure": ("motor_fault", "crash_detected")}


@dataclass(frozen=True)
class SoakConfig:
    drones: int = 10
    events: int = 10000
    seed: int = 1
    rate: float = 1.5  # events/s (10 drones serve about 2/s; faster only grows the queue)
    service: float = 0.5  # s at the event position
    fault_interval: float = 12.0  # s, mean time between faults (whole fleet)
    motor_failures: int = 2  # at most this many (a crashed drone stays out)
    station_rate: float = 25.0  # Hz: the fast sim runs the fleet loop at this rate
    size: float = 6.0  # m, square arena
    clearance: float = 0.55  # m: an event waits while another busy drone is this close to it
    max_attempts: int = 3  # UAVs lost on one event before it is failed
    relaunch_delay: float = 2.0  # s idle before the crew relaunches a drone
    failsafes: bool = True  # False: the baseline (fleet-level handling only: link loss, onboard faults)

    def validate(self) -> None:
        if not 1 <= self.drones <= 50:
            raise ValueError(f"drones: must be 1..50, got {self.drones}")
        if self.events < 1:
            raise ValueError("events: must be >= 1")
        for name in ("rate", "service", "fault_interval", "size", "clearance"):
            v = getattr(self, name)
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"{name}: must be a positive number, got {v}")
        side = math.ceil(math.sqrt(self.drones))
        if self.size / (side + 1) < 0.6:
            raise ValueError(f"size: {self.size} m is too small for {self.drones} drones 0.6 m apart")


@dataclass
class SoakResult:
    events: int
    served: int
    failed: dict[str, int]
    pending: int
    faults: dict[str, int]
    needing_reaction: int
    handled: int
    unhandled: list[str]
    min_separation: float
    rss_start_mb: float
    rss_end_mb: float
    crashes: list[str]
    collisions: int
    uncommanded_ticks: int
    sim_time: float
    wall_time: float
    ticks: int
    alerts: dict[str, int] = field(default_factory=dict)
    waiting_p50: float = 0.0
    waiting_p95: float = 0.0

    @property
    def memory_growth(self) -> float:
        return (self.rss_end_mb - self.rss_start_mb) / self.rss_start_mb if self.rss_start_mb else 0.0

    @property
    def ok(self) -> bool:
        return (self.pending == 0 and self.served + sum(self.failed.values()) == self.events and self.collisions == 0
                and self.handled == self.needing_reaction and self.uncommanded_ticks == 0
                and self.memory_growth < 0.10)

    def summary(self) -> str:
        fails = ", ".join(f"{n} {r}" for r, n in sorted(self.failed.items(), key=lambda x: -x[1])) or "none"
        faults = ", ".join(f"{n} {k}" for k, n in sorted(self.faults.items()))
        return "\n".join([
            f"soak: {self.events} events in {self.sim_time:.0f} s of station time "
            f"({self.wall_time:.0f} s wall, {self.ticks} ticks)",
            f"events served: {self.served}; failed with a reason: {sum(self.failed.values())} ({fails}); "
            f"unresolved: {self.pending}",
            f"waiting time: median {self.waiting_p50:.2f} s, 95th percentile {self.waiting_p95:.2f} s",
            f"faults injected: {sum(self.faults.values())} ({faults}); needing a reaction: {self.needing_reaction}, "
            f"handled: {self.handled}"
            + (f"; UNHANDLED: {'; '.join(self.unhandled[:5])}" if self.unhandled else ""),
            f"min separation {self.min_separation:.3f} m; collisions: {self.collisions}; "
            f"airborne ticks without commands: {self.uncommanded_ticks}",
            f"crashes: {len(self.crashes)}" + (f" ({'; '.join(self.crashes)})" if self.crashes else ""),
            f"memory: {self.rss_start_mb:.1f} MB after warm-up -> "
            f"{self.rss_end_mb:.1f} MB at the end ({100 * self.memory_growth:+.1f} %)",
            "result: " + ("PASS" if self.ok else "FAIL"),
        ])


def rss_mb() -> float:
    """Resident set size of this process (MB), from /proc (Linux)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6
    except OSError:
        import resource
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3


def soak_station_config(c: SoakConfig) -> StationConfig:
    side = math.ceil(math.sqrt(c.drones))
    gap = c.size / (side + 1)
    starts = [[gap * (1 + k % side), gap * (1 + k // side), 0.0] for k in range(c.drones)]
    data = {"arena": {"size": [c.size, c.size], "resolution": 0.1},
            "drone": [{"name": f"cf{k + 1}", "start": s} for k, s in enumerate(starts)],
            "station": {"rate": c.station_rate, "seed": c.seed},
            "sim": {"seed": c.seed, "battery_capacity_mah": 1e6},  # batteries swapped off-line; drops are injected
            "recording": {"enabled": False}}
    if not c.failsafes and "safety" in StationConfig.__dataclass_fields__:
        data["safety"] = {k: {"enabled": False} for k in ("mocap_loss", "battery", "geofence", "crash", "link")}
    return schema.load(StationConfig, data, "soak")


class EventServer:
    """FCFS events served by the nearest free UAV; work of lost UAVs handed on (fleet listener)."""

    def __init__(self, c: SoakConfig, fleet, hooks, rng: np.random.Generator, world) -> None:
        self.c, self.fleet, self.hooks, self.world = c, fleet, hooks, world
        gaps = rng.exponential(1.0 / c.rate, c.events)
        self.arrivals = np.cumsum(gaps) + 5.0
        lo, hi = 0.6, c.size - 0.6
        self.positions = np.column_stack((rng.uniform(lo, hi, (c.events, 2)), rng.uniform(0.4, 0.9, c.events)))
        self.next = 0
        self.queue: list[int] = []
        self.status = ["pending"] * c.events
        self.reason: dict[int, str] = {}
        self.attempts = np.zeros(c.events, dtype=int)
        self.waiting: list[float] = []
        self.n_final = 0
        n = len(fleet.names)
        self.task = np.full(n, -1)  # event each UAV serves
        self.t_assigned = np.zeros(n)
        self.t_arrived = np.full(n, np.nan)
        self.idle_since = np.full(n, np.nan)
        self.out: set[int] = set()
        hooks.on_drone_unavailable.append(self.on_unavailable)

    @property
    def done(self) -> bool:
        return self.next >= self.c.events and not self.queue and bool((self.task < 0).all())

    def final(self) -> int:
        return self.n_final

    def on_unavailable(self, name: str, reason: str) -> None:
        i = self.fleet.index[name]
        e = int(self.task[i])
        if e >= 0:
            self.task[i] = -1
            self.attempts[e] += 1
            if self.attempts[e] >= self.c.max_attempts:
                self._fail(e, f"{self.attempts[e]} UAVs lost on the way ({reason})")
            else:
                self.status[e] = "queued"
                self.queue.insert(0, e)

    def _fail(self, e: int, reason: str) -> None:
        self.n_final += 1
        self.status[e] = "failed"
        self.reason[e] = re.sub(r"-?\d+(\.\d+)?", "#", reason)  # one class per kind of reason

    def __call__(self, fleet) -> None:
        t = fleet.clock.now()
        while self.next < self.c.events and self.arrivals[self.next] <= t:
            self.status[self.next] = "queued"
            self.queue.append(self.next)
            self.next += 1
        est = fleet.estimate
        pos = est.position
        states = fleet.states
        for i in np.flatnonzero(self.task >= 0):
            self._progress(fleet, int(i), t, pos[i])
        free = [i for i, s in enumerate(states) if s == State.HOVERING and self.task[i] < 0 and est.valid[i]
                and self.hooks.is_available(fleet.names[i]) and self.hooks.owner[i] is None]
        if free and self.queue:
            self._assign(fleet, t, free, pos)
        self._crew(fleet, t)

    def _progress(self, fleet, i: int, t: float, p: np.ndarray) -> None:
        e = int(self.task[i])
        goal = self.positions[e]
        if np.isnan(self.t_arrived[i]):
            if fleet.states[i] == State.HOVERING and np.linalg.norm(p - goal) < 0.15:
                self.t_arrived[i] = t
                self.waiting.append(t - self.arrivals[e])
            elif t - self.t_assigned[i] > 8.0 + np.linalg.norm(goal - fleet.targets[i]) / 0.3:
                self.task[i] = -1
                self._fail(e, "not reached in time")
                if fleet.states[i] in (State.FLYING, State.HOVERING):
                    fleet.hover(i)
        elif t - self.t_arrived[i] >= self.c.service:
            self.n_final += 1
            self.status[e] = "served"
            self.task[i] = -1

    def _assign(self, fleet, t: float, free: list[int], pos: np.ndarray) -> None:
        """Oldest assignable event first: nearest free UAV. An event waits while a busy UAV
        (or one lost by radio, still in the air) works within `clearance` of it; free UAVs hovering there are moved to their
        parking spot
        (their start, raised) unless one of them is the one sent."""
        n = len(fleet.names)
        # up: flying, or lost (radio) while still in the air - never send another UAV where it is
        up = np.array([s in AIRBORNE or s == State.LOST for s in fleet.states])
        spot = np.where(up[:, None], fleet.targets, pos)  # where each UAV is or is going
        reserved: list[np.ndarray] = []
        for e in list(self.queue):
            if not free:
                break
            goal = self.positions[e]
            near = [j for j in range(n) if up[j] and min(np.linalg.norm(spot[j, :2] - goal[:2]),
                                                          np.linalg.norm(pos[j, :2] - goal[:2])) < self.c.clearance]
            if any(j not in free for j in near) or any(np.linalg.norm(r[:2] - goal[:2]) < self.c.clearance for r in reserved):
                continue  # another UAV works there: wait
            d = np.linalg.norm(pos[free] - goal, axis=1)
            i = free.pop(int(np.argmin(d)))
            for j in near:
                if j != i and j in free:
                    free.remove(j)
                    self._park(fleet, j)
            self.queue.remove(e)
            try:
                fleet.goto(i, goal, task=f"event {e}")
            except (UserError, TransitionError) as exc:
                self._fail(e, f"refused: {exc}")
                continue
            self.status[e] = "assigned"
            self.task[i] = e
            self.t_assigned[i] = t
            self.t_arrived[i] = np.nan
            reserved.append(goal)

    def _park(self, fleet, j: int) -> None:
        p = np.array(fleet.cfg.drones[j].start, dtype=float)
        p[2] = 0.5
        try:
            fleet.goto(j, p, task="parking")
        except (UserError, TransitionError):
            pass

    def _crew(self, fleet, t: float) -> None:
        """Relaunch idle drones that can fly; reset stopped ones once their fault is over."""
        faulted = set(int(f.index) for f in self.world.faults.active(self.world.k))
        crashed = self.world.crashed
        for i, s in enumerate(fleet.states):
            if i in self.out:
                continue
            if crashed[i]:
                self.out.add(i)
                continue
            if s not in (State.IDLE, State.EMERGENCY) or i in faulted:
                self.idle_since[i] = np.nan
                continue
            if np.isnan(self.idle_since[i]):
                self.idle_since[i] = t
            if t - self.idle_since[i] < self.c.relaunch_delay:
                continue
            try:
                if s == State.EMERGENCY:
                    fleet.reset(i)
                elif self.hooks.is_available(fleet.names[i]):
                    fleet.takeoff(i)
            except (UserError, TransitionError):
                pass
            self.idle_since[i] = np.nan


class FaultInjector:
    """Random faults on flying drones (seeded Poisson process); remembers what needs a reaction."""

    def __init__(self, c: SoakConfig, fleet, world, rng: np.random.Generator, safety: SafetyConfig) -> None:
        self.c, self.fleet, self.world, self.rng = c, fleet, world, rng
        self.gap_limit = safety.mocap_loss.gap_limit
        self.t_next = 8.0 + rng.exponential(c.fault_interval)
        self.injected: list[tuple[float, str, str, bool]] = []  # t, kind, drone, needs reaction
        self.motor = 0

    def __call__(self, fleet) -> None:
        t = fleet.clock.now()
        if t < self.t_next:
            return
        self.t_next = t + self.rng.exponential(self.c.fault_interval)
        flying = [i for i, s in enumerate(fleet.states) if s in (State.HOVERING, State.FLYING)]
        if not flying:
            return
        from sim.config import FaultKind, FaultSpec

        i = int(self.rng.choice(flying))
        name = fleet.names[i]
        kinds: list[FaultKind] = ["mocap_dropout", "mocap_dropout", "packet_loss", "link_loss", "battery_drop", "gust"]
        if self.motor < self.c.motor_failures:
            kinds.append("motor_failure")
        kind = cast(FaultKind, str(self.rng.choice(kinds)))  # one of `kinds`
        r = self.rng
        if kind == "mocap_dropout":
            dur = float(r.choice([0.08, r.uniform(0.5, 3.0)]))
            spec = FaultSpec(kind, name, t, dur, 1.0)
            needs = dur > self.gap_limit + 0.05
        elif kind == "packet_loss":
            spec, needs = FaultSpec(kind, name, t, float(r.uniform(1, 4)), float(r.uniform(0.1, 0.4))), False
        elif kind == "link_loss":
            spec, needs = FaultSpec(kind, name, t, float(r.uniform(0.3, 1.5))), True
        elif kind == "battery_drop":
            spec, needs = FaultSpec(kind, name, t, float(r.uniform(8, 20)), float(r.uniform(0.6, 0.9))), True
        elif kind == "gust":
            ang = r.uniform(0, 2 * np.pi)
            spec = FaultSpec(kind, name, t, float(r.uniform(1, 3)), float(r.uniform(2, 6)),
                             direction=(float(np.cos(ang)), float(np.sin(ang)), 0.0))
            needs = False
        else:
            self.motor += 1
            spec, needs = FaultSpec(kind, name, t, 5.0, 1.0, motor=int(r.integers(1, 5))), True
        self.world.inject(spec)
        self.injected.append((t, kind, name, needs))


class SafetyMonitor:
    """Separation (ground truth), airborne drones without commands, alerts (station outbox tap)."""

    def __init__(self, station) -> None:
        self.world = station.backend.world
        self.min_sep = math.inf
        self.uncommanded = 0
        self.alerts: list[msg.Alert] = []
        station.outbox.taps.append(self._tap)

    def _tap(self, key: str, payload: bytes) -> None:
        if key.endswith("/alerts"):
            self.alerts.append(msg.decode(msg.Alert, payload))

    def __call__(self, fleet) -> None:
        p = self.world.positions
        up = p[:, 2] > 0.1
        if up.sum() > 1:
            q = p[up]
            d = np.linalg.norm(q[:, None] - q[None], axis=-1)
            d[np.diag_indices(len(q))] = np.inf
            self.min_sep = min(self.min_sep, float(d.min()))
        kind = fleet.controller.kind
        valid = fleet.estimate.valid
        self.uncommanded += sum(1 for i, s in enumerate(fleet.states) if s in AIRBORNE and (kind[i] == 0 or not valid[i]))


def handled_faults(injected, alerts: list[msg.Alert], window: float = 3.0) -> tuple[int, int, list[str]]:
    """(needing a reaction, handled, descriptions of unhandled ones)."""
    need = handled = 0
    missing = []
    for t, kind, drone, needs in injected:
        if not needs:
            continue
        need += 1
        want = REACTIONS[kind]
        if any(a.drone == drone and a.kind in want and t - 1e-6 <= a.t <= t + window for a in alerts):
            handled += 1
        else:
            missing.append(f"{kind} on {drone} at {t:.1f} s")
    return need, handled, missing


def run_soak(c: SoakConfig, progress=None) -> SoakResult:
    """Run the soak in lockstep simulation; `progress(final_events, total)` now and then."""
    from groundstation.app.station import Station

    c.validate()
    cfg = soak_station_config(c)
    safety = SafetyConfig()
    station = Station(cfg, "soak", bus=False, record=False, realtime=False)
    rng = np.random.default_rng(c.seed)
    fleet, world = station.fleet, station.backend.world
    marks: dict[str, float | None] = {"rss0": None}
    last = [0.0]
    wall0 = time.perf_counter()
    max_time = 60.0 + 3.0 * c.events / c.rate + 20.0 * c.events / c.drones

    def until(fl) -> bool:
        n_final = server.final()
        if marks["rss0"] is None and n_final >= max(1, c.events // 10):
            marks["rss0"] = rss_mb()
        if progress and fl.clock.now() - last[0] >= 60:
            last[0] = fl.clock.now()
            progress(n_final, c.events)
        return server.done

    try:
        station.start()  # installs the failsafes of the config's [safety] (all off for the baseline)
        installed = [f for f in getattr(station, "failsafes", []) if f.hooks is not None]
        if not installed and c.failsafes:
            installed = install_failsafes(station, safety)
        from groundstation.safety import SafetyHooks
        hooks = hooks_of(installed) if installed else SafetyHooks(fleet.names)
        server = EventServer(c, fleet, hooks, rng, world)
        faults = FaultInjector(c, fleet, world, rng, safety)
        monitor = SafetyMonitor(station)
        fleet.listeners += [server, faults, monitor]
        station.run(lambda fl: fl.tick_count >= 3)  # first poses in: never take off blind
        for i in range(len(fleet.names)):
            fleet.takeoff(i)
        try:
            station.run(until, max_time=max_time)
        except UserError:  # out of station time: the unresolved events are counted and fail the soak
            log.warning("soak: station time ran out after %g s; the events still open count as unresolved", max_time)
        for listener in (server, faults):  # the end: no more relaunches or faults while everyone lands
            fleet.listeners.remove(listener)
    finally:
        rss_end = rss_mb()
        station.shutdown(land_timeout=20.0)
    need, handled, missing = handled_faults(faults.injected, monitor.alerts)
    crashes = [f"{a.drone} at {a.t:.1f} s: {a.text}" for a in monitor.alerts if a.kind == "sim.crash"]
    collisions = sum("collided" in s for s in crashes)
    failed = Counter(server.reason[e] for e in range(c.events) if server.status[e] == "failed")
    w = np.array(server.waiting) if server.waiting else np.zeros(1)
    return SoakResult(
        events=c.events, served=server.status.count("served"), failed=dict(failed),
        pending=c.events - server.final(), faults=dict(Counter(k for _, k, _, _ in faults.injected)),
        needing_reaction=need, handled=handled, unhandled=missing, min_separation=monitor.min_sep,
        rss_start_mb=marks["rss0"] or rss_end, rss_end_mb=rss_end, crashes=crashes, collisions=collisions,
        uncommanded_ticks=monitor.uncommanded, sim_time=station.clock.now(), wall_time=time.perf_counter() - wall0,
        ticks=fleet.tick_count, alerts=dict(Counter(a.kind for a in monitor.alerts)),
        waiting_p50=float(np.percentile(w, 50)), waiting_p95=float(np.percentile(w, 95)))


def add_arguments(p: argparse.ArgumentParser) -> None:
    d = SoakConfig()
    p.add_argument("--drones", type=int, default=d.drones)
    p.add_argument("--events", type=int, default=d.events)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--rate", type=float, default=d.rate, help=f"events per second (default {d.rate})")
    p.add_argument("--service", type=float, default=d.service, help="seconds at each event")
    p.add_argument("--fault-interval", type=float, default=d.fault_interval, help="mean seconds between faults")
    p.add_argument("--motor-failures", type=int, default=d.motor_failures, help="at most this many motor failures")
    p.add_argument("--station-rate", type=float, default=d.station_rate, help="fleet loop rate in Hz for the fast sim")


def run(args: argparse.Namespace) -> int:
    try:
        c = schema.load(SoakConfig, {"drones": args.drones, "events": args.events, "seed": args.seed, "rate": args.rate,
                                     "service": args.service, "fault_interval": args.fault_interval,
                                     "motor_failures": args.motor_failures, "station_rate": args.station_rate},
                        "command line")
    except UserError as exc:
        raise UserError(str(exc).replace("command line: ", "--")) from None
    result = run_soak(c, progress=lambda k, n: print(f"  {k}/{n} events final", flush=True))
    print(result.summary())
    return 0 if result.ok else 1
