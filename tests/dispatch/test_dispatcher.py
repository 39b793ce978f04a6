"""Dispatcher: m closest by path length, non-crossing ties, FCFS waiting, lifecycle."""
import numpy as np
import pytest

from groundstation.core.arena import Arena, Box
from groundstation.dispatch import (
    DispatchConfig,
    Dispatcher,
    Event,
    EventError,
    EventState,
    GoTo,
    SeparationConfig,
    StatusChange,
    polylines_cross,
)
from groundstation.planning import PlanningGrid, path_clear


class Kinematic:
    """UAVs that fly their GoTo waypoints at constant speed (test stand-in for the fleet)."""

    def __init__(self, positions, speeds):
        self.pos = np.array(positions, float)
        self.speeds = np.asarray(speeds, float)
        self.paths = {}

    def apply(self, actions):
        for a in actions:
            if isinstance(a, GoTo):
                self.paths[a.uav] = [w for w in a.path.waypoints[1:]]

    def step(self, dt):
        for u, wps in list(self.paths.items()):
            budget = self.speeds[u] * dt
            while wps and budget > 0:
                d = wps[0] - self.pos[u]
                n = np.linalg.norm(d)
                if n <= budget:
                    self.pos[u] = wps.pop(0)
                    budget -= n
                else:
                    self.pos[u] += d / n * budget
                    budget = 0
            if not wps:
                del self.paths[u]


def run(d, sim, t_end, dt=0.05, available=None, t0=0.0, events=()):
    """Lockstep loop; submits `events` at their arrival times. Returns all actions."""
    pending = sorted(events, key=lambda e: e.arrival_time)
    log = []
    t = t0
    avail = np.ones(d.n, bool) if available is None else available
    while t <= t_end + 1e-9:
        while pending and pending[0].arrival_time <= t + 1e-9:
            d.submit(pending.pop(0))
        acts = d.tick(t, sim.pos, avail)
        sim.apply(acts)
        log += [(t, a) for a in acts]
        sim.step(dt)
        t = round(t + dt, 9)
    return log


def statuses(log, eid):
    return [a.event.status for _, a in log if isinstance(a, StatusChange) and a.event.id == eid]


WALL = Arena([10.0, 10.0], 0.1, [Box([4.0, 0.0], [4.4, 8.0])])


def test_picks_the_m_closest_by_path_length_not_straight_line():
    grid = PlanningGrid(WALL)
    # event right of the wall; UAV 0 is straight-line closest but behind the wall
    pos = np.array([[3.0, 2.0, 1.0], [8.0, 7.0, 1.0], [9.0, 2.0, 1.0], [1.0, 9.0, 1.0]])
    d = Dispatcher(grid, np.ones(4))
    d.submit(Event("e", (5.5, 2.0), m=2, service_time=1.0))
    acts = d.tick(0.0, pos, np.ones(4, bool))
    goto = {a.uav: a for a in acts if isinstance(a, GoTo)}
    assert set(goto) == {1, 2}
    assert d.event("e").status is EventState.ASSIGNED and set(d.event("e").uavs) == {1, 2}
    for a in goto.values():
        assert a.purpose == "event" and a.event_id == "e"
        assert path_clear(grid, a.path.waypoints)
    ends = np.array([a.path.waypoints[-1] for a in goto.values()])
    assert np.linalg.norm(ends[0] - ends[1]) >= SeparationConfig().distance - 1e-9
    assert np.all(np.linalg.norm(ends[:, :2] - [5.5, 2.0], axis=1) <= SeparationConfig().distance)


def _tie_setup(with_crossing_traffic):
    grid = PlanningGrid(Arena([10.0, 10.0], 0.1))
    # UAVs 0 and 1 are exactly as far from the event at (5.05, 5.05); UAV 2 flies x = 4.05
    # from (4.05, 8.05) to (4.05, 1.05), crossing UAV 0's way to the event but not UAV 1's.
    pos = np.array([[3.05, 5.05, 1.0], [7.05, 5.05, 1.0], [4.05, 8.05, 1.0]])
    d = Dispatcher(grid, np.ones(3))
    if with_crossing_traffic:
        d.submit(Event("far", (4.05, 1.05), m=1, service_time=100.0))
        first = d.tick(0.0, pos, np.array([False, False, True]))
        assert [a.uav for a in first if isinstance(a, GoTo)] == [2]
    d.submit(Event("tie", (5.05, 5.05), m=1, service_time=1.0))
    acts = d.tick(0.1, pos, np.ones(3, bool))
    return [a for a in acts if isinstance(a, GoTo) and a.event_id == "tie"]


def test_tie_prefers_paths_that_do_not_cross():
    plain = _tie_setup(False)
    assert [a.uav for a in plain] == [0]         # pure tie: lowest index
    crossing = _tie_setup(True)
    assert [a.uav for a in crossing] == [1]      # UAV 0's path would cross UAV 2's
    assert not polylines_cross(crossing[0].path.waypoints, np.array([[4.05, 8.05], [4.05, 1.05]]))


def test_event_needing_more_uavs_than_free_waits_and_is_served_later_fcfs():
    grid = PlanningGrid(Arena([10.0, 10.0], 0.1))
    pos = [[1.0, 1.0, 1.0], [2.0, 1.0, 1.0], [9.0, 9.0, 1.0]]
    events = [Event("big1", (1.5, 3.0), m=2, service_time=2.0, arrival_time=0.0),
              Event("big2", (8.0, 8.0), m=2, service_time=1.0, arrival_time=0.5),
              Event("small", (9.0, 5.0), m=1, service_time=1.0, arrival_time=1.0)]
    d = Dispatcher(grid, np.ones(3))
    sim = Kinematic(pos, np.ones(3))
    log = run(d, sim, 40.0, events=events)
    for eid in ("big1", "big2", "small"):
        assert statuses(log, eid) == [EventState.QUEUED, EventState.ASSIGNED, EventState.IN_SERVICE,
                                      EventState.DONE]
    e1, e2, e3 = d.event("big1"), d.event("big2"), d.event("small")
    # big2 had to wait for big1's UAVs to be released; small (FCFS) did not overtake it
    assert e2.assigned_time >= e1.end_time - 1e-9
    assert e3.assigned_time >= e2.assigned_time
    assert 2 in e2.uavs and 0 < e2.waiting_time
    # in service exactly when the m-th UAV arrived; done after the service time
    assert e1.end_time == pytest.approx(e1.service_start + 2.0)


def test_allow_overtake_serves_a_later_smaller_event_first():
    grid = PlanningGrid(Arena([10.0, 10.0], 0.1))
    pos = np.array([[1.0, 1.0, 1.0], [2.0, 1.0, 1.0], [9.0, 9.0, 1.0]])
    d = Dispatcher(grid, np.ones(3), DispatchConfig(allow_overtake=True))
    d.submit(Event("big1", (1.5, 3.0), m=2, service_time=5.0))
    d.tick(0.0, pos, np.ones(3, bool))
    d.submit(Event("big2", (8.0, 8.0), m=2, service_time=1.0))
    d.submit(Event("small", (9.0, 5.0), m=1, service_time=1.0))
    d.tick(0.1, pos, np.ones(3, bool))
    assert d.event("big2").status is EventState.QUEUED
    assert d.event("small").status is EventState.ASSIGNED and d.event("small").uavs == (2,)


@pytest.mark.parametrize("policy", ["fcfs", "overtake"])
def test_a_long_queue_costs_no_search_per_decision_while_too_few_uavs_are_free(policy, monkeypatch):
    """The soak's queue grows to thousands of events (more arrive than the fleet serves): a
    decision must not try each of them (the 10,000-event soak never ended), only those that
    the free UAVs could serve; the outcome is the same as trying them all."""
    grid = PlanningGrid(Arena([10.0, 10.0], 0.1))
    pos = np.array([[1.0, 1.0, 1.0], [3.0, 1.0, 1.0], [5.0, 1.0, 1.0]])
    d = Dispatcher(grid, np.ones(3), DispatchConfig(policy=policy))
    tried: list[str] = []
    attempt = d._attempt
    monkeypatch.setattr(d, "_attempt", lambda eid, *a, **k: tried.append(eid) or attempt(eid, *a, **k))
    for k in range(3):                                # every UAV busy for a long time
        d.submit(Event(f"busy{k}", tuple(pos[k, :2] + [0.0, 2.0]), m=1, service_time=1e3))
    d.tick(0.0, pos, np.ones(3, bool))
    assert len(tried) == 3 and not d.free_uavs(np.ones(3, bool))
    rng = np.random.default_rng(0)
    for k in range(2000):
        d.submit(Event(f"q{k}", tuple(rng.uniform(1.0, 9.0, 2)), m=2, service_time=1.0, arrival_time=0.1))
    d.submit(Event("single", (9.0, 9.0), m=1, service_time=1.0, arrival_time=0.1))
    for k in range(20):                               # no UAV free: no event tried, however long the queue
        d.tick(0.1 + 0.05 * k, pos, np.ones(3, bool))
    assert len(tried) == 3 and len(d.queue) == 2001
    d.fail("busy0", "cancelled", 1.2)                 # one UAV free: the m = 2 events cannot use it
    d.tick(1.25, pos, np.ones(3, bool))
    if policy == "overtake":                          # the m = 1 event at the back gets it, nothing else is tried
        assert tried[3:] == ["single"] and d.event("single").status is EventState.ASSIGNED
    else:                                             # FCFS: the head waits, nothing behind it goes
        assert tried[3:] == [] and d.event("single").status is EventState.QUEUED
    assert all(d.event(f"q{k}").status is EventState.QUEUED for k in range(2000))


def test_a_uav_taken_away_puts_its_event_back_at_the_front_and_it_is_reassigned_at_once():
    grid = PlanningGrid(Arena([10.0, 10.0], 0.1))
    pos = np.array([[1.0, 1.0, 1.0], [2.0, 1.0, 1.0], [9.0, 9.0, 1.0]])
    d = Dispatcher(grid, np.ones(3))
    d.submit(Event("e", (1.5, 3.0), m=2, service_time=5.0))
    d.tick(0.0, pos, np.ones(3, bool))
    assert d.event("e").uavs == (0, 1)
    d.submit(Event("later", (8.0, 8.0), m=1, service_time=5.0, arrival_time=0.4))
    acts = d.tick(0.5, pos, np.array([True, False, True]))  # UAV 1 taken (a failsafe, the operator)
    ev = d.event("e")
    statuses = [a.event.status for a in acts if isinstance(a, StatusChange) and a.event.id == "e"]
    assert statuses == [EventState.QUEUED, EventState.ASSIGNED], statuses  # back at the front, then reassigned
    assert ev.status is EventState.ASSIGNED and set(ev.uavs) == {0, 2}  # before the later event
    assert d.event("later").status is EventState.QUEUED


def test_a_uav_taken_and_given_back_between_two_ticks_does_not_keep_its_event():
    """A geofence hold and return (or an operator's goto then release) inside one decision:
    the UAV is available at both ticks but no longer flies the event's path."""
    grid = PlanningGrid(Arena([10.0, 10.0], 0.1))
    pos = np.array([[1.0, 1.0, 1.0], [2.0, 1.0, 1.0], [9.0, 9.0, 1.0]])
    d = Dispatcher(grid, np.ones(3))
    d.submit(Event("e", (1.5, 3.0), m=1, service_time=5.0))
    d.tick(0.0, pos, np.ones(3, bool))
    (u,) = d.event("e").uavs
    d.take_away(u, 0.5)
    assert d.event("e").status is EventState.QUEUED and "taken away" in d.event("e").reason
    acts = d.tick(0.5, pos, np.ones(3, bool))
    ev = d.event("e")
    assert ev.status is EventState.ASSIGNED  # reassigned in the same tick, a new path sent
    assert any(isinstance(a, GoTo) and a.event_id == "e" for a in acts)


def test_an_event_whose_uavs_keep_being_taken_fails_with_a_reason():
    grid = PlanningGrid(Arena([10.0, 10.0], 0.1))
    pos = np.array([[1.0, 1.0, 1.0], [2.0, 1.0, 1.0]])
    d = Dispatcher(grid, np.ones(2), DispatchConfig(max_requeues=2))
    d.submit(Event("e", (1.5, 3.0), m=1, service_time=5.0))
    d.tick(0.0, pos, np.ones(2, bool))
    for k in range(3):
        u = d.event("e").uavs[0]
        avail = np.ones(2, bool)
        avail[u] = False
        d.tick(0.5 + k, pos, avail)
    ev = d.event("e")
    assert ev.status is EventState.FAILED and "taken away" in ev.reason


def test_unreachable_event_fails_with_reason_and_bad_submissions_are_rejected():
    ring = [Box([6.0, 6.0], [9.0, 6.3]), Box([6.0, 8.7], [9.0, 9.0]), Box([6.0, 6.0], [6.3, 9.0]),
            Box([8.7, 6.0], [9.0, 9.0])]
    grid = PlanningGrid(Arena([10.0, 10.0], 0.1, ring))
    d = Dispatcher(grid, np.ones(2))
    d.submit(Event("inside", (7.5, 7.5)))
    d.tick(0.0, np.array([[1.0, 1.0], [2.0, 1.0]]), np.ones(2, bool))
    assert d.event("inside").status is EventState.FAILED and "can reach" in d.event("inside").reason
    with pytest.raises(EventError, match="id already used"):
        d.submit(Event("inside", (1.0, 1.0)))
    with pytest.raises(EventError, match="out of range"):
        d.submit(Event(d.next_id(), (1.0, 1.0), m=3))


def test_busy_uav_that_will_be_free_sooner_is_used_when_enabled():
    grid = PlanningGrid(Arena([12.0, 4.0], 0.1))
    pos = [[1.0, 2.0, 1.0], [11.0, 2.0, 1.0]]
    events = [Event("first", (1.5, 2.0), m=1, service_time=2.0, arrival_time=0.0),
              Event("next", (2.5, 2.0), m=1, service_time=1.0, arrival_time=1.0)]
    waits = {}
    for use_busy in (False, True):
        d = Dispatcher(grid, np.ones(2), DispatchConfig(use_busy=use_busy))
        sim = Kinematic(pos, np.ones(2))
        run(d, sim, 20.0, events=events)
        assert d.event("next").status is EventState.DONE
        waits[use_busy] = (d.event("next").waiting_time, d.event("next").uavs)
    assert waits[False][1] == (1,)        # the free UAV 10 m away
    assert waits[True][1] == (0,)         # the busy one, free after ~1.5 s, 1 m away
    assert waits[True][0] < waits[False][0] - 5.0


def test_recoverage_runs_when_the_free_set_changes():
    grid = PlanningGrid(Arena([10.0, 10.0], 0.1))
    table = {1: [[5.0, 5.0]], 2: [[3.0, 5.0], [7.0, 5.0]], 3: [[2.0, 5.0], [5.0, 5.0], [8.0, 5.0]]}
    d = Dispatcher(grid, np.ones(3), coverage=lambda s: np.array(table[len(s)]))
    sim = Kinematic([[1.0, 1.0, 1.0], [5.0, 1.0, 1.0], [9.0, 1.0, 1.0]], np.ones(3))
    log = run(d, sim, 12.0, events=[Event("e", (5.0, 8.0), m=1, service_time=1.0, arrival_time=6.0)])
    cov = [(t, a.uav) for t, a in log if isinstance(a, GoTo) and a.purpose == "coverage"]
    assert sorted(u for t, u in cov if t == 0.0) == [0, 1, 2]
    assert d.event("e").status is EventState.DONE
    # after the event took UAV 1 (the centre one), the other two spread to the 2-UAV table
    after = {u for t, u in cov if 6.0 <= t < 7.0}
    assert after == {0, 2}
    np.testing.assert_allclose(np.sort(sim.pos[[0, 2], 0]), [2.0, 8.0], atol=0.2)  # moved back at the end


def test_losing_a_reserved_busy_uav_requeues_both_its_events():
    grid = PlanningGrid(Arena([12.0, 4.0], 0.1))
    d = Dispatcher(grid, np.ones(2), DispatchConfig(use_busy=True))
    sim = Kinematic([[1.0, 2.0, 1.0], [11.0, 2.0, 1.0]], np.ones(2))
    run(d, sim, 1.5, events=[Event("first", (1.5, 2.0), m=1, service_time=5.0, arrival_time=0.0),
                             Event("next", (2.5, 2.0), m=1, service_time=1.0, arrival_time=1.0)])
    assert d.event("first").status is EventState.IN_SERVICE
    assert d.event("next").status is EventState.ASSIGNED and d.event("next").uavs == (0,)
    d.tick(1.6, sim.pos, np.array([False, True]))
    first, nxt = d.event("first"), d.event("next")
    assert {first.status, nxt.status} == {EventState.ASSIGNED, EventState.QUEUED}  # UAV 1 takes one, the other waits
    assert 1 in (first.uavs + nxt.uavs) and "taken away" in (first.reason + nxt.reason)
    assert d.task_of(0) is None


def test_home_mode_sends_each_freed_uav_back_to_its_own_point():
    grid = PlanningGrid(Arena([10.0, 10.0], 0.1))
    home = np.array([[1.0, 1.0], [9.0, 1.0]])
    d = Dispatcher(grid, np.ones(2), home=home)
    sim = Kinematic([[1.0, 1.0, 1.0], [9.0, 1.0, 1.0]], np.ones(2))
    log = run(d, sim, 20.0, events=[Event("e", (2.0, 6.0), m=1, service_time=1.0, arrival_time=0.5)])
    assert d.event("e").status is EventState.DONE and d.event("e").uavs == (0,)
    homes = [a.uav for _, a in log if isinstance(a, GoTo) and a.purpose == "coverage"]
    assert homes == [0]
    np.testing.assert_allclose(sim.pos[:, :2], home, atol=1e-6)


def test_poisson_stream_is_served_completely_in_fcfs_order():
    from groundstation.coverage.scenario import EventClass
    from groundstation.dispatch import poisson_events

    arena = Arena([6.0, 4.0], 0.05, [Box([2.9, 0.0], [3.1, 2.8])])
    grid = PlanningGrid(arena)
    classes = [EventClass(m=1, rate=2.0, density="uniform"),
               EventClass(m=2, rate=1.0, density="gaussian", mean=[4.5, 1.0], sigma=[0.5, 0.5])]
    events = poisson_events(arena, classes, 0.3, seed=11, count=25, service_time=2.0)
    table = {1: [[3.0, 3.4]], 2: [[1.5, 2.0], [4.5, 1.2]], 3: [[1.5, 2.0], [4.1, 1.1], [4.9, 1.1]],
             4: [[1.5, 2.0], [4.5, 1.7], [4.1, 1.1], [4.9, 1.1]]}
    d = Dispatcher(grid, np.ones(4), coverage=lambda s: np.array(table[len(s)]))
    sim = Kinematic([[0.3, 0.3, 1.0], [0.6, 0.3, 1.0], [0.9, 0.3, 1.0], [1.2, 0.3, 1.0]], np.ones(4))
    log = run(d, sim, events[-1].arrival_time + 40.0, dt=0.1, events=events)
    done = [d.event(e.id) for e in events]
    assert all(e.status is EventState.DONE for e in done)
    assigned = [e.assigned_time for e in done]
    assert assigned == sorted(assigned)                       # first come, first served
    assert all(e.waiting_time >= 0 and len(e.uavs) == e.m for e in done)
    # every GoTo path stays clear of the inflated wall
    assert all(path_clear(grid, a.path.waypoints) for _, a in log if isinstance(a, GoTo))


def test_event_in_a_corner_still_gets_separated_reachable_slots():
    grid = PlanningGrid(Arena([6.0, 4.0], 0.05))
    d = Dispatcher(grid, np.ones(3))
    sim = Kinematic([[1.0, 1.0, 1.0], [1.0, 2.0, 1.0], [1.0, 3.0, 1.0]], np.ones(3))
    run(d, sim, 15.0, events=[Event("corner", (5.93, 0.08), m=3, service_time=1.0)])
    ev = d.event("corner")
    assert ev.status is EventState.DONE
    ends = sim.pos[:, :2]
    assert grid.point_clear(ends).all()
    dd = np.linalg.norm(ends[:, None] - ends[None], axis=2)[np.triu_indices(3, 1)]
    assert dd.min() >= SeparationConfig().distance - 1e-9
    assert np.linalg.norm(ends - [5.93, 0.08], axis=1).max() < 1.0


LEGAL = {EventState.QUEUED: {EventState.ASSIGNED, EventState.FAILED},
         EventState.ASSIGNED: {EventState.IN_SERVICE, EventState.FAILED, EventState.QUEUED},  # QUEUED: a UAV taken
         EventState.IN_SERVICE: {EventState.DONE, EventState.FAILED, EventState.QUEUED}}


@pytest.mark.parametrize("seed,use_busy", [(0, False), (1, True), (2, False), (3, True)])
def test_random_streams_with_losses_keep_the_invariants(seed, use_busy):
    rng = np.random.default_rng(seed)
    grid = PlanningGrid(WALL)
    free = WALL.centres[grid.free.ravel()]
    n = 5
    d = Dispatcher(grid, rng.uniform(0.5, 1.5, n), DispatchConfig(use_busy=use_busy),
                   coverage=lambda s: free[np.linspace(0, len(free) - 1, len(s) + 2).astype(int)[1:-1]])
    sim = Kinematic(np.column_stack([free[rng.choice(len(free), n)], np.ones(n)]), d.speeds)
    avail = np.ones(n, bool)
    last = {}
    t = 0.0
    for step in range(4000):             # events arrive for 120 s, then the queue must drain
        if step < 1200 and rng.random() < 0.03:
            d.submit(Event(d.next_id(), tuple(free[rng.integers(len(free))]), m=int(rng.integers(1, 4)),
                           service_time=float(rng.uniform(0, 3)), arrival_time=t))
        if step == 400:
            avail[int(rng.integers(n))] = False          # one UAV lost for good
        acts = d.tick(t, sim.pos, avail)
        sim.apply([a for a in acts if not (isinstance(a, GoTo) and not avail[a.uav])])
        for a in acts:
            if isinstance(a, StatusChange):
                prev = last.get(a.event.id)
                assert prev is None and a.event.status is EventState.QUEUED or a.event.status in LEGAL[prev]
                last[a.event.id] = a.event.status
            if isinstance(a, GoTo):
                assert avail[a.uav] and path_clear(grid, a.path.waypoints)
        # a UAV serves at most one event at a time; the m UAVs of an event are distinct
        active = [e for e in d.events.values() if e.status in (EventState.ASSIGNED, EventState.IN_SERVICE)]
        busy_now = [u for e in active for u in e.uavs if d.task_of(u) == e.id]
        assert len(busy_now) == len(set(busy_now))
        assert all(len(set(e.uavs)) == e.m for e in active)
        sim.step(0.1)
        t = round(t + 0.1, 9)
        if step > 1200 and all(e.status in (EventState.DONE, EventState.FAILED) for e in d.events.values()):
            break
    statuses_now = [e.status for e in d.events.values()]
    assert len(statuses_now) > 20 and set(statuses_now) <= {EventState.DONE, EventState.FAILED}
    assert statuses_now.count(EventState.DONE) >= len(statuses_now) - 2     # only the lost UAV's event(s) fail
    for e in d.events.values():
        if e.status is EventState.DONE:
            assert e.waiting_time >= 0 and e.end_time == pytest.approx(e.service_start + e.service_time)


def test_stacked_slots_for_an_event_differ_in_height_only():
    grid = PlanningGrid(Arena([10.0, 10.0], 0.1))
    cfg = DispatchConfig(separation=SeparationConfig(mode="stack", vertical=0.5, floor=0.3, ceiling=2.0))
    d = Dispatcher(grid, np.ones(2), cfg)
    sim = Kinematic([[1.0, 5.0, 1.0], [9.0, 5.0, 1.0]], np.ones(2))
    run(d, sim, 12.0, events=[Event("e", (5.0, 5.0), m=2, service_time=1.0)])
    assert d.event("e").status is EventState.DONE
    np.testing.assert_allclose(sim.pos[:, :2], [[5.0, 5.0], [5.0, 5.0]], atol=1e-6)
    assert sorted(sim.pos[:, 2]) == pytest.approx([0.75, 1.25])
