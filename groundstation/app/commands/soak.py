"""`groundstation soak --drones 10 --events 10000`: a long simulated run of the real mission with random faults.

The station's own group system serves a seeded Poisson stream of events (classes m = 1 and
m = 2): coverage placement, dispatch of the m closest UAVs by path length, re-coverage of
the free ones. Random faults (mocap dropout, packet and link loss, battery drop, gusts, a
few motor failures) hit flying drones all the way through; the failsafes take the drones
they must (the command authority tells the group system, which puts their events back at
the front of the queue); a crew relaunches drones that can fly again (the lab swaps
batteries and resets stopped drones; crashed ones stay out). The run ends when every event
is served or failed with a reason. Printed: events served / failed (reasons), faults
injected and answered, the longest an event waited while enough healthy free UAVs idled,
min separation, memory growth, crashes, collisions.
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
from groundstation.dispatch.events import EventState
from groundstation.loop.statemachine import AIRBORNE, State, TransitionError
from groundstation.safety import SafetyConfig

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
    rate: float = 0.8  # events/s: 10 drones serve ~0.96/s (a fifth need two UAVs); faster only grows the queue
    service: float = 0.5  # s at the event position
    fault_interval: float = 12.0  # s, mean time between faults (whole fleet)
    motor_failures: int = 2  # at most this many (a crashed drone stays out)
    station_rate: float = 25.0  # Hz: the fast sim runs the fleet loop at this rate
    size: float = 6.0  # m, square arena
    pair_share: float = 0.2  # share of events that need two UAVs at once (m = 2)
    relaunch_delay: float = 2.0  # s idle before the crew relaunches a drone
    failsafes: bool = True  # False: the baseline (fleet-level handling only: link loss, onboard faults)

    def validate(self) -> None:
        if not 1 <= self.drones <= 50:
            raise ValueError(f"drones: must be 1..50, got {self.drones}")
        if self.events < 1:
            raise ValueError("events: must be >= 1")
        if not 0 <= self.pair_share <= 1:
            raise ValueError(f"pair_share: must be within 0..1, got {self.pair_share}")
        for name in ("rate", "service", "fault_interval", "size"):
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
    idle_wait_max: float = 0.0  # s: longest an event waited while enough healthy free UAVs hovered idle
    decision_p50_ms: float = 0.0
    decision_p99_ms: float = 0.0

    @property
    def memory_growth(self) -> float:
        return (self.rss_end_mb - self.rss_start_mb) / self.rss_start_mb if self.rss_start_mb else 0.0

    @property
    def ok(self) -> bool:
        return (self.pending == 0 and self.served + sum(self.failed.values()) == self.events and self.collisions == 0
                and self.handled == self.needing_reaction and self.uncommanded_ticks == 0
                and self.memory_growth < 0.10 and self.idle_wait_max <= 1.0)

    def summary(self) -> str:
        fails = ", ".join(f"{n} {r}" for r, n in sorted(self.failed.items(), key=lambda x: -x[1])) or "none"
        faults = ", ".join(f"{n} {k}" for k, n in sorted(self.faults.items()))
        return "\n".join([
            f"soak: {self.events} events in {self.sim_time:.0f} s of station time "
            f"({self.wall_time:.0f} s wall, {self.ticks} ticks)",
            f"events served: {self.served}; failed with a reason: {sum(self.failed.values())} ({fails}); "
            f"unresolved: {self.pending}",
            f"waiting time: median {self.waiting_p50:.2f} s, 95th percentile {self.waiting_p95:.2f} s; "
            f"longest wait while enough healthy free UAVs idled: {self.idle_wait_max:.2f} s",
            f"group system decisions: p50 {self.decision_p50_ms:.2f} ms, p99 {self.decision_p99_ms:.2f} ms",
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
            "station": {"rate": c.station_rate, "seed": c.seed, "max_duration": 0},  # the soak ends on its own
            "sim": {"seed": c.seed, "battery_capacity_mah": 1e6},  # batteries swapped off-line; drops are injected
            "recording": {"enabled": False},
            "mission": {"event_rate": c.rate, "event_count": c.events, "first_event": 5.0, "service_time": c.service,
                        "events": [{"m": 1, "rate": 1.0 - c.pair_share, "density": "uniform"}]
                        + ([{"m": 2, "rate": c.pair_share, "density": "uniform"}] if c.pair_share > 0 else []),
                        "coverage_restarts": 2,
                        # a waiting pair must not hold back single events a free UAV can serve now
                        "dispatch": {"allow_overtake": True, "separation": {"distance": 0.6}}}}
    if not c.failsafes and "safety" in StationConfig.__dataclass_fields__:
        data["safety"] = {k: {"enabled": False} for k in ("mocap_loss", "battery", "geofence", "crash", "link")}
    return schema.load(StationConfig, data, "soak")


class Crew:
    """The lab crew (fleet listener): relaunches drones that can fly again into the mission
    (a landed drone nobody holds, a stopped one once reset), never a crashed one."""

    def __init__(self, c: SoakConfig, world) -> None:
        self.c, self.world = c, world
        self.idle_since: dict[int, float] = {}
        self.out: set[int] = set()
        self.relaunches = 0

    def __call__(self, fleet) -> None:
        t = fleet.clock.now()
        faulted = {int(f.index) for f in self.world.faults.active(self.world.k)}
        crashed = self.world.crashed
        for i, s in enumerate(fleet.states):
            if i in self.out:
                continue
            if crashed[i]:
                self.out.add(i)
                continue
            if s not in (State.IDLE, State.EMERGENCY) or i in faulted:
                self.idle_since.pop(i, None)
                continue
            if t - self.idle_since.setdefault(i, t) < self.c.relaunch_delay:
                continue
            try:
                holder = fleet.authority.holder(i) or ""
                if s == State.EMERGENCY or holder.startswith("failsafe:"):
                    fleet.reset(i, source="operator")  # the crew checks it and clears the stop or the hold
                elif fleet.authority.may(i, "mission"):
                    fleet.takeoff(i, source="mission")  # back into the mission's pool once it hovers
                    self.relaunches += 1
            except (UserError, TransitionError):
                pass
            self.idle_since.pop(i, None)


class IdleWatch:
    """The longest an event waited while enough healthy free UAVs hovered idle (fleet listener):
    a queued event of class m with at least m UAVs that the mission may use, hovering, and
    bound to no event in progress."""

    def __init__(self, group) -> None:
        self.group = group
        self.since: dict[str, float] = {}
        self.longest = 0.0
        self.worst = ""

    def __call__(self, fleet) -> None:
        g = self.group
        if not g.enabled:
            return
        t = fleet.clock.now()
        # the group system's index of open events, not its whole history (this runs every tick)
        bound = {u for s in (EventState.ASSIGNED, EventState.IN_SERVICE) for e in g.in_status(s).values() for u in e.uavs}
        avail = g.available()
        idle = sum(1 for i, s in enumerate(fleet.states)
                   if avail[i] and s == State.HOVERING and i not in bound and not fleet.tasks[i].startswith("event"))
        queued = g.in_status(EventState.QUEUED) if idle else {}  # m >= 1: no UAV idle, no event waits for one
        waiting = {eid: e for eid, e in queued.items() if e.m <= idle}
        for eid in list(self.since):
            if eid not in waiting:
                del self.since[eid]
        for eid in waiting:
            t0 = self.since.setdefault(eid, t)
            if t - t0 > self.longest:
                self.longest, self.worst = t - t0, f"{eid} at {t0:.1f} s"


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
    rng = np.random.default_rng(c.seed + 1000)  # faults: a stream of their own
    fleet, world = station.fleet, station.backend.world
    marks: dict[str, float | None] = {"rss0": None}
    last = [0.0]
    wall0 = time.perf_counter()
    max_time = 60.0 + 3.0 * c.events / c.rate + 20.0 * c.events / c.drones

    def until(fl) -> bool:
        n_final = group.final_count  # kept by the group system: no scan of the history every tick
        if marks["rss0"] is None and n_final >= max(1, c.events // 10):
            marks["rss0"] = rss_mb()
        if progress and fl.clock.now() - last[0] >= 60:
            last[0] = fl.clock.now()
            progress(n_final, c.events)
        return group.finished and group.started_at is not None

    try:
        station.start()  # installs the failsafes of the config's [safety] (all off for the baseline)
        group = station.enable_group_system(False, progress=False)  # the coverage table before take-off
        crew = Crew(c, world)
        faults = FaultInjector(c, fleet, world, rng, safety)
        monitor = SafetyMonitor(station)
        idle = IdleWatch(group)
        fleet.listeners += [crew, faults, monitor, idle]
        station.run(lambda fl: fl.tick_count >= 3)  # first poses in: never take off blind
        for i in range(len(fleet.names)):
            fleet.takeoff(i, source="mission")
        station.run(lambda fl: all(s != State.TAKING_OFF for s in fl.states), max_time=30.0)
        group.set_enabled(True)
        try:
            station.run(until, max_time=max_time)
        except UserError:  # out of station time: the unresolved events are counted and fail the soak
            log.warning("soak: station time ran out after %g s; the events still open count as unresolved", max_time)
        for listener in (crew, faults):  # the end: no more relaunches or faults while everyone lands
            fleet.listeners.remove(listener)
    finally:
        rss_end = rss_mb()
        station.shutdown(land_timeout=20.0)
    need, handled, missing = handled_faults(faults.injected, monitor.alerts)
    crashes = [f"{a.drone} at {a.t:.1f} s: {a.text}" for a in monitor.alerts if a.kind == "sim.crash"]
    collisions = sum("collided" in s for s in crashes)
    events = list(group.history.values())
    failed = Counter(re.sub(r"-?\d+(\.\d+)?", "#", e.reason) for e in events if e.status.value == "failed")
    w = group.waiting_times()
    w = w if len(w) else np.zeros(1)
    dec = np.array(group.decision_seconds) * 1e3 if group.decision_seconds else np.zeros(1)
    return SoakResult(
        events=c.events, served=sum(e.status.value == "done" for e in events), failed=dict(failed),
        pending=c.events - sum(e.status.value in ("done", "failed") for e in events),
        faults=dict(Counter(k for _, k, _, _ in faults.injected)),
        needing_reaction=need, handled=handled, unhandled=missing, min_separation=monitor.min_sep,
        rss_start_mb=marks["rss0"] or rss_end, rss_end_mb=rss_end, crashes=crashes, collisions=collisions,
        uncommanded_ticks=monitor.uncommanded, sim_time=station.clock.now(), wall_time=time.perf_counter() - wall0,
        ticks=fleet.tick_count, alerts=dict(Counter(a.kind for a in monitor.alerts)),
        waiting_p50=float(np.percentile(w, 50)), waiting_p95=float(np.percentile(w, 95)),
        idle_wait_max=idle.longest, decision_p50_ms=float(np.percentile(dec, 50)),
        decision_p99_ms=float(np.percentile(dec, 99)))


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
