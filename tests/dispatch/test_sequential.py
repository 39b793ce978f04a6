"""Sequential dispatch (report VIII): the planner against brute force, and the dispatcher's
promises: no event waits while idle UAVs could start it as early as planned, the ageing
bound holds on adversarial streams, seed-determinism, FCFS waits in light traffic, the
queue policy from a config, and events put back when a UAV is taken away."""
import dataclasses
import itertools
import math

import numpy as np
import pytest

from groundstation.core.arena import Arena, Box
from groundstation.core.errors import ConfigError
from groundstation.core.schema import load
from groundstation.dispatch import DispatchConfig, Dispatcher, Event, EventState, GoTo, poisson_events
from groundstation.dispatch.sequential import BIG, plan_queue, schedule, warm
from groundstation.mission.experiment import SIM_DISPATCH, Simulation, dispatch_for
from groundstation.planning import PlanningGrid

ARENA = Arena([10.0, 8.0], 0.2, [Box([4.9, 0.0], [5.1, 5.0])])
HOMES = np.array([[1.0, 1.0, 1.0], [9.0, 1.0, 1.0], [1.0, 7.0, 1.0], [9.0, 7.0, 1.0]])


@pytest.fixture(scope="module")
def grid():
    return PlanningGrid(ARENA)


def simulate(grid, events, policy="sequential", homes=HOMES, speeds=None, **kw):
    """Serve `events` with UAVs parked at `homes` (each flies back to its own home)."""
    speeds = np.ones(len(homes)) if speeds is None else speeds
    cfg = dispatch_for(policy, dataclasses.replace(SIM_DISPATCH, **kw))
    sim = Simulation("start", grid, speeds, cfg, homes, home=homes)
    return sim


def line(n_uavs, xs_events):
    """UAVs at x = 0, 1, ...; events on the same line (1-D travel times, for hand checks)."""
    uav = np.arange(n_uavs, dtype=float)
    ev = np.asarray(xs_events, float)
    return np.abs(uav[:, None] - ev[None, :]), np.abs(ev[:, None] - ev[None, :])


# ---- the planner (pure) -------------------------------------------------------------------
def test_schedule_by_hand():
    # UAV 0 at x=0 free now, UAV 1 at x=1 busy until t=4; events at x=0.5 (m=2), x=3 (m=1)
    lead, hop = line(2, [0.5, 3.0])
    ready = np.array([0.0, 4.0])
    w, start, chosen = schedule([0, 1], ready, lead, hop, np.ones(2), [2, 1], [2.0, 1.0], [0.0, 0.0])
    # event 0 waits for UAV 1: 4 + 0.5; then event 1: UAV 0 from 0.5 after 6.5 -> 9.0, UAV 1 the same
    assert start[0] == pytest.approx(4.5) and chosen[0].tolist() == [True, True]
    assert start[1] == pytest.approx(6.5 + 2.5) and chosen[1].tolist() == [True, False]
    assert w == pytest.approx(4.5 + 9.0)
    w2, start2, _ = schedule([1, 0], ready, lead, hop, np.ones(2), [2, 1], [2.0, 1.0], [0.0, 0.0])
    # the other order: UAV 0 serves event 1 first (t = 3..4) and is back at x = 0.5 at 6.5
    assert start2[1] == pytest.approx(3.0) and start2[0] == pytest.approx(6.5) and w2 == pytest.approx(9.5)


@pytest.mark.parametrize("seed", range(6))
def test_plan_reaches_the_brute_force_optimum_on_small_queues(seed):
    rng = np.random.default_rng(seed)
    n, E = 3, 6
    lead = rng.uniform(0.5, 8.0, (n, E))
    pts = rng.uniform(0, 8, (E, 2))
    hop = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    ready = np.where(rng.random(n) < 0.5, 0.0, rng.uniform(0, 6, n))
    m = rng.choice([1, 2, 3], E, p=[0.6, 0.3, 0.1])
    service, arrival = rng.uniform(1, 4, E), -rng.uniform(0, 10, E)
    speeds = rng.uniform(0.5, 1.5, n)
    best = min(schedule(p, ready, lead, hop, speeds, m, service, arrival)[0] for p in itertools.permutations(range(E)))
    plan = plan_queue(ready, lead, hop, speeds, m, service, arrival, seed=seed, budget=10.0)
    assert plan.wait == pytest.approx(best, rel=1e-9)
    assert plan.wait <= plan.fcfs_wait + 1e-9
    assert sorted(plan.order.tolist()) == list(range(E))
    w, start, _ = schedule(plan.order, ready, lead, hop, speeds, m, service, arrival)
    assert w == pytest.approx(plan.wait) and np.allclose(start, plan.start)


def test_pinned_events_keep_the_head_and_the_plan_is_deterministic():
    rng = np.random.default_rng(3)
    n, E = 4, 12
    lead = rng.uniform(0.5, 8.0, (n, E))
    hop = rng.uniform(0.5, 8.0, (E, E))
    hop = (hop + hop.T) / 2
    np.fill_diagonal(hop, 0.0)
    m = rng.choice([1, 2, 3], E)
    args = (np.zeros(n), lead, hop, np.ones(n), m, np.full(E, 3.0), -np.arange(E, 0, -1.0))
    pinned = np.zeros(E, bool)
    pinned[[2, 7]] = True
    warm()
    a = plan_queue(*args, pinned, seed=5, budget=10.0, max_evals=3000)
    b = plan_queue(*args, pinned, seed=5, budget=10.0, max_evals=3000)
    assert a.order[:2].tolist() == [2, 7]
    assert a.order.tolist() == b.order.tolist() and a.wait == b.wait and a.evaluations == b.evaluations
    assert a.evaluations <= 3000 + 2
    free = plan_queue(*args, seed=5, budget=10.0)
    assert free.wait <= a.wait + 1e-9           # pinning can only cost
    for e in range(E):                          # each UAV's first event is the first in the order using it
        for u in plan_uavs(a, e):
            assert a.first[u] == next(k for k in a.order if u in plan_uavs(a, k))


def plan_uavs(plan, e):
    return set(int(u) for u in plan.uavs[e])


def test_an_event_that_cannot_get_m_uavs_is_big():
    lead, hop = line(2, [1.0])
    w, start, chosen = schedule([0], np.array([0.0, np.inf]), lead, hop, np.ones(2), [2], [1.0], [0.0])
    assert start[0] == BIG and not chosen[0].any() and w >= BIG


# ---- the dispatcher ---------------------------------------------------------------------
def heavy_stream(seed, count=70, rate=0.6, classes=((1, 3.0), (2, 1.0), (3, 0.5))):
    class C:
        def __init__(self, m, rate):
            self.m, self.rate, self.density, self.mean, self.sigma = m, rate, "uniform", None, None
    return poisson_events(ARENA, [C(m, r) for m, r in classes], rate, seed=seed, count=count, service_time=2.0)


def check_no_idle_waiting(sim, log):
    """After every decision: no queued event has m idle UAVs (free, not held back by the plan
    for a later departure) that could start it no later than the plan does."""
    d = sim.d
    orig = d.tick

    def tick(t, positions, available):
        out = orig(t, positions, available)
        free = [u for u in d.free_uavs(available) if u not in d.deferred]
        busy = [u for u in range(d.n) if u not in free and u not in d.deferred]
        for eid in d.queue:
            ev = d.event(eid)
            if len(free) < ev.m:
                continue
            assert busy, f"t={t:.2f}: {eid} waits with every UAV idle"
            assert d.plan is not None and eid in d.plan_ids
            k = d.plan_ids.index(eid)
            f = d._field(eid)
            soonest = np.sort(t + f.lengths(np.asarray(positions)[free]) / d.speeds[free])[ev.m - 1]
            assert soonest > d.plan.start[k] + d.config.tie_tolerance - 1e-9, (t, eid)
            log.append((t, eid))
        return out
    d.tick = tick


def test_no_event_waits_while_idle_uavs_could_start_it_as_early(grid):
    stream = heavy_stream(1)
    sim = simulate(grid, stream)
    waited: list = []
    check_no_idle_waiting(sim, waited)
    sim.serve(stream)
    evs = sim.d.events
    assert all(evs[e.id].status is EventState.DONE for e in stream)
    assert waited                                  # the property was tested on real waits (m idle UAVs)
    assert len(sim.d.plan_seconds) > 20


def test_sequential_beats_fcfs_and_overtake_in_heavy_traffic_and_is_deterministic(grid):
    stream = heavy_stream(2)
    means = {}
    for policy in ("fcfs", "overtake", "sequential"):
        sim = simulate(grid, stream, policy)
        sim.serve(stream)
        evs = sim.d.events
        means[policy] = np.mean([evs[e.id].waiting_time for e in stream])
    assert simulate_and_waits(grid, stream) == simulate_and_waits(grid, stream)     # deterministic
    assert means["sequential"] < 0.8 * means["fcfs"] and means["sequential"] < means["overtake"]


def simulate_and_waits(grid, stream, **kw):
    sim = simulate(grid, stream, **kw)
    sim.serve(stream)
    return [sim.d.events[e.id].waiting_time for e in stream]


def adversarial(n_small=60, gap=1.5):
    """UAV 0 busy for 12 s, then an m = 3 event, then a steady flow of m = 1 events close to
    the two free UAVs: overtaking them all never leaves three UAVs free at once."""
    evs = [Event("busy", (9.0, 6.5), m=1, service_time=12.0, arrival_time=0.0),
           Event("big", (2.5, 6.0), m=3, service_time=2.0, arrival_time=0.5)]
    rng = np.random.default_rng(4)
    for i in range(n_small):
        x, y = rng.uniform([0.5, 0.5], [4.0, 3.0])
        evs.append(Event(f"s{i}", (float(x), float(y)), m=1, service_time=1.5, arrival_time=1.0 + gap * i))
    return evs


def overtaken_of(sim, stream):
    evs = sim.d.events
    return {e.id: evs[e.id].assigned_time - sim.d.overtaken[e.id] for e in stream if e.id in sim.d.overtaken}


def test_the_ageing_bound_holds_where_overtaking_starves_the_big_event(grid):
    stream = adversarial()
    homes = HOMES[:3]
    over = simulate(grid, stream, "overtake", homes=homes)
    over.serve(stream)
    starved = overtaken_of(over, stream)["big"]
    bound = 10.0
    seq = simulate(grid, stream, "sequential", homes=homes, max_overtake=bound)
    seq.serve(stream)
    got = overtaken_of(seq, stream)
    assert all(seq.d.events[e.id].status is EventState.DONE for e in stream)
    # the big event waited for UAV 0's 12 s job and was overtaken; it is assigned within the
    # bound (its UAVs are not reserved elsewhere here: nothing to add)
    assert 0 < got["big"] <= bound + 1e-6
    assert starved > 3 * bound                   # without the rule the stream starves it
    assert max(got.values()) <= bound + 1e-6
    # FCFS makes the small events wait behind it instead
    fcfs = simulate(grid, stream, "fcfs", homes=homes)
    fcfs.serve(stream)
    w = lambda sim: np.mean([sim.d.events[e.id].waiting_time for e in stream])  # noqa: E731
    assert w(seq) < w(fcfs)


@pytest.mark.parametrize("seed, rate", [(3, 0.3), (4, 0.3), (5, 0.8)])
def test_the_ageing_bound_on_random_heavy_streams(grid, seed, rate):
    """Once an event is due (overtaken for max_overtake), no later event gets UAVs before it
    (even in overload, rate 0.8/s: the queue grows without end); in heavy but stable traffic
    its overtaken time is at most the bound plus one event's flight and service."""
    stream = heavy_stream(seed, count=60, rate=rate)
    bound = 8.0
    sim = simulate(grid, stream, max_overtake=bound)
    sim.serve(stream)
    evs = sim.d.events
    got = overtaken_of(sim, stream)
    assert len(got) >= 5, "hardly anything was overtaken: the stream does not test the bound"
    for eid, first in sim.d.overtaken.items():
        e = evs[eid]
        due = first + bound
        passed = [f.id for f in stream if f.arrival_time > e.arrival_time
                  and due + 1e-9 < evs[f.id].assigned_time < e.assigned_time - 1e-9]
        assert not passed, f"{eid} due at {due:.2f}, assigned {e.assigned_time:.2f}, overtaken by {passed}"
    if rate < 0.5:
        drain = math.hypot(10.0, 8.0) + 2.0     # the arena diagonal at 1 m/s, and a service
        assert max(got.values()) <= bound + drain
        assert any(v > bound - 1e-6 for v in got.values())     # the rule did act


def test_light_traffic_gives_the_fcfs_waits(grid):
    """With the fleet idle when events come, the plan is FCFS's choice: the m closest. A
    little more traffic: the odd event that meets a busy UAV finishing close by waits for it
    rather than for a far free one (so it differs, and only for the better)."""
    stream = heavy_stream(5, count=40, rate=0.005)
    a = np.array(simulate_and_waits(grid, stream, policy="fcfs"))
    b = np.array(simulate_and_waits(grid, stream, policy="sequential"))
    assert abs(b.mean() - a.mean()) <= 0.01 * a.mean()
    stream = heavy_stream(5, count=40, rate=0.01)
    a = np.array(simulate_and_waits(grid, stream, policy="fcfs"))
    b = np.array(simulate_and_waits(grid, stream, policy="sequential"))
    differ = np.abs(a - b) > 1e-9
    assert differ.sum() <= 2 and np.all(b[differ] < a[differ])


def test_a_uav_taken_away_puts_its_event_back_at_the_front(grid):
    d = Dispatcher(grid, np.ones(3), DispatchConfig(policy="sequential"))
    pos = HOMES[:3].copy()
    avail = np.ones(3, bool)
    d.submit(Event("a", (2.0, 2.0), m=2, service_time=5.0))
    d.submit(Event("b", (8.0, 6.0), m=1, service_time=5.0, arrival_time=0.1))
    d.tick(0.0, pos, avail)
    assert d.event("a").status is EventState.ASSIGNED
    u = d.event("a").uavs[0]
    avail[u] = False
    acts = d.tick(0.5, pos, avail)
    a = d.event("a")
    assert a.status is EventState.QUEUED and a.uavs == () and a.reason.startswith("requeued: UAV")
    assert d.queue[0] == "a" and u not in d.free_uavs(avail)
    assert all(g.uav != u for g in acts if isinstance(g, GoTo))
    avail[u] = True                                # back: "a" gets two UAVs again
    d.tick(1.0, pos, avail)
    assert d.event("a").status is EventState.ASSIGNED and len(d.event("a").uavs) == 2


def test_policy_from_a_config_and_the_deprecated_alias():
    cfg = load(DispatchConfig, {"policy": "sequential", "max_overtake": 20.0}, "station.toml", "mission.dispatch")
    assert cfg.mode == "sequential" and cfg.max_overtake == 20.0
    assert load(DispatchConfig, {"allow_overtake": True}, "s.toml").mode == "overtake"
    assert DispatchConfig().mode == "fcfs"
    with pytest.raises(ConfigError, match="mission.dispatch.policy"):
        load(DispatchConfig, {"policy": "edf"}, "station.toml", "mission.dispatch")
    with pytest.raises(ConfigError, match="allow_overtake"):
        load(DispatchConfig, {"policy": "sequential", "allow_overtake": True}, "s.toml")
    with pytest.raises(ConfigError, match="max_overtake"):
        load(DispatchConfig, {"policy": "sequential", "max_overtake": -1.0}, "s.toml")


def test_a_plan_at_every_change_not_at_every_tick(grid):
    d = Dispatcher(grid, np.ones(2), DispatchConfig(policy="sequential"))
    pos, avail = HOMES[:2].copy(), np.ones(2, bool)
    d.submit(Event("big", (2.0, 2.0), m=2, service_time=5.0))
    d.submit(Event("small", (8.0, 6.0), m=1, service_time=5.0, arrival_time=0.1))
    d.tick(0.0, pos, avail)
    n = len(d.plan_seconds)
    assert n == 1 and len(d.queue) == 1            # one event waits for a UAV of the other
    for k in range(1, 20):                          # the loop ticks; nothing changes
        d.tick(0.01 * k, pos, avail)
    assert len(d.plan_seconds) <= n + 1
    d.submit(Event("third", (5.0, 7.0), m=1, service_time=1.0, arrival_time=0.3))
    before = len(d.plan_seconds)
    d.tick(0.3, pos, avail)                         # a change: planned again, with the new event
    assert len(d.plan_seconds) == before + 1 and "third" in d.plan_ids
