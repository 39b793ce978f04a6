"""Command authority: one owner per drone, a fixed precedence, the previous owner told;
and the product's flows that meet it (a failsafe during a mission, an operator command
during a failsafe, the operator taking a drone from the mission and giving it back)."""
from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np
import pytest

from groundstation.app.config import load_config
from groundstation.app.station import Station
from groundstation.bus import messages as m
from groundstation.bus.session import Bus
from groundstation.core.errors import UserError
from groundstation.dispatch.events import EventState
from groundstation.loop.authority import SOURCES, Authority, failsafe
from groundstation.loop.statemachine import State
from sim.config import FaultSpec
from tests.core.test_station_sim import small_station


def test_precedence_take_refuse_release_and_the_owner_is_told():
    a = Authority(["cf1", "cf2"])
    told = []
    a.listeners.append(lambda i, old, new: told.append((i, old, new)))
    assert a.take(0, "mission") and a.holder(0) == "mission"
    assert a.take(0, "operator")  # higher: takes it, the mission is told at once
    assert not a.take(0, "mission") and a.refusal(0, "mission").holder == "operator"
    assert "cf1 is held by operator" in str(a.refusal(0, "script"))
    assert a.take(0, failsafe("battery")) and not a.take(0, "operator")
    assert a.take(0, failsafe("crash")) and not a.take(0, failsafe("battery"))
    assert a.take(0, "estop") and not a.take(0, failsafe("crash"))
    assert not a.release(0, "operator") and a.holder(0) == "estop"
    a.clear(0)
    assert a.holder(0) is None and a.may(0, "script")
    assert told == [(0, None, "mission"), (0, "mission", "operator"), (0, "operator", "failsafe:battery"),
                    (0, "failsafe:battery", "failsafe:crash"), (0, "failsafe:crash", "estop"), (0, "estop", None)]
    assert SOURCES[0] == "estop" and SOURCES[-3:] == ("operator", "mission", "script")
    with pytest.raises(ValueError, match="unknown command source"):
        a.may(1, "root")


def test_may_all_is_may_for_every_drone_after_any_sequence_of_takes_and_releases():
    rng = np.random.default_rng(3)
    a = Authority([f"cf{k}" for k in range(6)])
    for _ in range(300):
        i, src = int(rng.integers(6)), SOURCES[rng.integers(len(SOURCES))]
        op = rng.integers(3)
        a.take(i, src) if op == 0 else a.release(i, src) if op == 1 else a.clear(i) if rng.random() < 0.2 else None
        for s in SOURCES:
            assert a.may_all(s).tolist() == [a.may(k, s) for k in range(6)]


@pytest.fixture
def mission_station(tmp_path, port):
    cfg = load_config(small_station(tmp_path, port, n=3))
    cfg = dataclasses.replace(cfg, mission=dataclasses.replace(cfg.mission, event_count=0))
    st = Station(cfg, "small", bus=False, record=False)
    st.start()
    f = st.fleet
    for i in range(3):
        f.takeoff(i, source="mission")
    st.run(lambda fl: all(s == State.HOVERING for s in fl.states), max_time=20)
    st.enable_group_system(True, progress=False)
    yield st
    st.shutdown()


def test_operator_takes_a_drone_from_the_mission_its_event_is_reassigned_in_the_same_tick(mission_station):
    st = mission_station
    f, g = st.fleet, st.group
    eid = g.add_event([3.2, 3.2], 1, 20.0)
    st.run(lambda fl: g.history.get(eid) is not None and g.history[eid].status is EventState.ASSIGNED, max_time=5)
    (u,) = g.history[eid].uavs
    ticks0 = f.tick_count
    st.drone_command(f.names[u], m.Command(action="hover"))  # the operator takes it: mission told
    assert f.authority.holder(u) == "operator"
    st.run(lambda fl: g.history[eid].uavs not in ((), (u,)), max_time=2)
    assert f.tick_count - ticks0 <= 1  # reassigned in the next decision (lockstep: that tick)
    ev = g.history[eid]
    assert ev.status is EventState.ASSIGNED and u not in ev.uavs
    assert "taken away" in ev.reason
    with pytest.raises(UserError, match="held by operator"):
        f.goto(u, [1.0, 1.0, 0.8], source="mission")
    # the operator gives it back: it rejoins the pool (the next re-coverage moves it)
    st.drone_command(f.names[u], m.Command(action="release"))
    assert f.authority.holder(u) is None
    st.run(lambda fl: fl.authority.holder(u) == "mission", max_time=5)
    st.run(lambda fl: g.history[eid].status is EventState.DONE, max_time=60)


def test_operator_commands_are_refused_while_a_failsafe_holds_the_drone(mission_station):
    st = mission_station
    f = st.fleet
    st.backend.world.inject(FaultSpec("battery_drop", "cf2", at=st.clock.now(), magnitude=0.6))
    st.run(lambda fl: fl.authority.holder(1) == "failsafe:battery", max_time=10)
    with pytest.raises(UserError, match="cf2 is held by failsafe:battery; operator may not command it"):
        st.drone_command("cf2", m.Command(action="goto", position=[2.0, 2.0, 1.0]))
    # an emergency stop is never refused
    assert st.drone_command("cf2", m.Command(action="estop")).ok
    assert f.authority.holder(1) == "estop" and f.states[1] == State.EMERGENCY
    assert not st.group.available()[1]


@pytest.mark.latency
@pytest.mark.timeout(120)
def test_estop_under_a_flood_of_1000_queries_from_another_session_is_applied_within_20_ms(tmp_path, port):
    cfg = load_config(small_station(tmp_path, port, n=2))
    cfg = dataclasses.replace(cfg, station=dataclasses.replace(cfg.station, clock="realtime"))
    st = Station(cfg, "small", record=False, realtime=True)
    stop = threading.Event()
    runner = threading.Thread(target=lambda: st.run(lambda fl: stop.is_set()), daemon=True)
    flooder = Bus(dataclasses.replace(cfg.bus, listen=[], connect=[f"tcp/127.0.0.1:{port}"]), listen=[])
    operator = Bus(dataclasses.replace(cfg.bus, listen=[], connect=[f"tcp/127.0.0.1:{port}"]), listen=[])
    try:
        st.start()
        runner.start()
        f = st.fleet
        operator.request(f"{cfg.bus.prefix}/drone/cf1/cmd", m.Command(action="takeoff"), timeout=5)
        deadline = time.monotonic() + 20
        while f.states[0] != State.HOVERING:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        answered = []
        bogus = m.encode(m.Command(action="goto", position=[99.0, 99.0, 99.0]))  # refused, each one
        for _ in range(1000):  # non-blocking queries: the flood is in the station's queue at once
            flooder.session.get(f"{cfg.bus.prefix}/drone/cf2/cmd", handler=lambda r: answered.append(r),
                                payload=bogus, timeout=10.0)
        applied: list[float] = []
        f.authority.listeners.append(lambda i, old, new: applied.append(time.perf_counter())
                                     if i == 0 and new == "estop" else None)
        time.sleep(0.002)
        t0 = time.perf_counter()
        reply = operator.request(f"{cfg.bus.prefix}/drone/cf1/cmd", m.Command(action="estop"), timeout=5)
        assert reply.ok and applied and f.states[0] == State.EMERGENCY
        dt = applied[0] - t0
        assert dt < 0.020, f"estop applied {dt * 1e3:.1f} ms after it was sent, behind a 1000-query flood"
        deadline = time.monotonic() + 10
        while len(answered) < 1000 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert len(answered) == 1000  # the flood is answered too, each refused with a reason
        assert np.mean([b"outside the arena" in r.ok.payload.to_bytes() for r in answered]) == 1.0
    finally:
        stop.set()
        runner.join(timeout=10)
        flooder.close()
        operator.close()
        st.shutdown()


def test_an_operator_land_above_a_landed_drone_lands_clear_of_it(tmp_path, port):
    """The operator's `land` (drone and fleet commands) lands clear of a drone on the floor, as
    the failsafes and the station's shutdown do, not straight down onto it."""
    cfg = load_config(small_station(tmp_path, port, n=2))  # cf1 at (0.5, 0.5), cf2 at (1.5, 0.5)
    st = Station(cfg, "small", bus=False, record=False)
    try:
        st.start()
        f = st.fleet
        f.takeoff(0)
        st.run(lambda fl: fl.states[0] == State.HOVERING, max_time=20)
        f.goto(0, np.array([1.5, 0.5, 0.8]))  # right above cf2
        st.run(lambda fl: fl.states[0] == State.HOVERING, max_time=30)
        reply = st.drone_command("cf1", m.Command(action="land"))
        assert reply.ok and "landing at" in reply.message, reply
        st.run(lambda fl: fl.states[0] == State.IDLE, max_time=30)
        w = st.backend.world
        assert np.linalg.norm(w.positions[0, :2] - w.positions[1, :2]) >= f.cfg.separation - 0.05
        assert not [a for a in f.alerts if "crash" in a.kind]
        f.authority.take(0, "estop")
        with pytest.raises(UserError, match="held by estop"):
            st.drone_command("cf1", m.Command(action="land"))  # refused before anything is planned
    finally:
        st.shutdown()
