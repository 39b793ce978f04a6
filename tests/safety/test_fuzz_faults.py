"""Fault commands under generated input (issue 16): every `fault` request from the bus is refused in
one line naming the argument, or injects a fault within its documented bounds; the simulator and
the loop go on (no NaN wind, no drone lost from mocap for good, no internal error). Also the loop's
own alert when a wall-paced loop misses its deadlines."""
from __future__ import annotations

import math
import re
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import event as hypothesis_event
from hypothesis import strategies as st

from groundstation.app.station import Station
from groundstation.bus import messages as msg
from groundstation.core.errors import UserError
from groundstation.loop.statemachine import State
from sim.config import MAX_FAULT_TIME, MIN_GUST_DIRECTION, FaultSpec
from tests.safety.fuzzing import WEIRD, to_json
from tests.safety.harness import station_config

EXTREME = st.sampled_from([1e307, 1e308, -1e308, 1e-320, -1e-320, 0.0, -0.0, -1.0, 3600.0, 3600.5, 30.0, 30.1, 2**53,
                           2**53 + 1, True, False, "1", None])
ARG_VALUES = {
    "drone": st.one_of(st.sampled_from(["cf1", "cf2", "cf9", ""]), st.text(max_size=5)),
    "kind": st.one_of(st.sampled_from(["mocap_dropout", "packet_loss", "link_loss", "motor_failure", "battery_drop",
                                       "gust"]), st.text(max_size=6)),
    "duration": st.one_of(st.floats(0.01, 2.0), EXTREME, WEIRD),
    "magnitude": st.one_of(st.floats(-2.0, 2.0), EXTREME, WEIRD),
    "motor": st.one_of(st.integers(-2, 6), EXTREME),
    "direction": st.one_of(st.lists(st.one_of(st.floats(-2, 2), EXTREME), min_size=3, max_size=3), WEIRD),
    "delay": st.one_of(st.floats(0.0, 1.0), EXTREME, WEIRD),
}


@st.composite
def fault_args(draw) -> dict:
    args = {"drone": draw(st.sampled_from(["cf1", "cf2"])), "kind": draw(ARG_VALUES["kind"])}
    for name in draw(st.lists(st.sampled_from(sorted(ARG_VALUES)), max_size=4, unique=True)):
        args[name] = draw(ARG_VALUES[name])
    if draw(st.booleans()):
        args[draw(st.text(min_size=1, max_size=5))] = draw(WEIRD)
    return args


@pytest.fixture(scope="module")
def station():
    s = Station(station_config(n=2), "faults", bus=False, record=False)
    s.start()
    s.fleet.takeoff(0)
    s.run(lambda fl: fl.states[0] == State.HOVERING, max_time=15)
    yield s
    s.shutdown(land_timeout=5)


@settings(max_examples=150, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(args=fault_args())
def test_fuzz_fault_commands_refuse_naming_the_argument_or_inject_a_bounded_fault(station, args):
    world = station.backend.world
    n0 = len(world.faults.faults)
    try:  # the bus edge: the JSON the station receives, decoded, then the command
        cmd = msg.decode(msg.Command, to_json({"action": "fault", "args": args}), "gs/fleet/cmd",
                         max_bytes=msg.MAX_REQUEST_BYTES)
        reply = station.fleet_command(cmd)
    except UserError as exc:
        text = str(exc)
        assert text.strip() and "\n" not in text and "internal error" not in text and "np." not in text
        assert len(world.faults.faults) == n0  # refused: nothing injected
        return
    assert reply.ok and "np." not in reply.message, reply
    hypothesis_event("injected")
    spec: FaultSpec = world.faults.faults[-1].spec
    now = station.clock.now()
    assert now <= spec.at <= now + 3600 + 1e-6 and spec.at <= MAX_FAULT_TIME
    assert spec.duration == math.inf or 0 < spec.duration <= 3600
    assert abs(spec.magnitude) <= 30 and 1 <= spec.motor <= 4
    if spec.kind == "gust":
        assert math.hypot(*spec.direction) >= MIN_GUST_DIRECTION
    station.run(lambda fl: fl.clock.now() >= now + 0.05)
    assert np.all(np.isfinite(world.positions))


def test_the_simulator_and_the_loop_go_on_after_the_fuzz(station):
    world = station.backend.world
    t0 = station.clock.now()
    station.run(lambda fl: fl.clock.now() >= t0 + 0.5)
    assert np.all(np.isfinite(world.positions)) and np.all(np.isfinite(world.velocities))


def test_a_gust_whose_direction_underflows_is_refused_and_the_drone_stays_tracked():
    s = Station(station_config(n=1), "gust", bus=False, record=False)
    try:
        s.start()
        s.fleet.takeoff(0)
        s.run(lambda fl: fl.states[0] == State.HOVERING, max_time=15)
        with pytest.raises(UserError, match="direction"):
            s.fleet_command(msg.Command(action="fault", args={"drone": "cf1", "kind": "gust", "magnitude": 2.0,
                                                              "direction": [1e-320, 0.0, 0.0]}))
        with pytest.raises(UserError, match="delay"):
            s.fleet_command(msg.Command(action="fault", args={"drone": "cf1", "kind": "gust", "delay": 1e307}))
        with pytest.raises(UserError, match="duration"):
            s.fleet_command(msg.Command(action="fault", args={"drone": "cf1", "kind": "gust", "duration": 1e308}))
        t0 = s.clock.now()
        s.run(lambda fl: fl.clock.now() >= t0 + 1.0)
        assert s.fleet.estimate is not None and s.fleet.estimate.valid[0] and s.fleet.states[0] == State.HOVERING
        assert np.all(np.isfinite(s.backend.world.positions))
    finally:
        s.shutdown()


def test_a_loop_that_keeps_missing_its_deadlines_raises_an_alert():
    s = Station(station_config(n=1), "slow", bus=False, record=False, realtime=True)
    try:
        s.start()
        alerts: list[msg.Alert] = []
        s.outbox.taps.append(lambda key, p: alerts.append(msg.decode(msg.Alert, p)) if key.endswith("/alerts") else None)
        s.fleet.listeners.append(lambda fl: time.sleep(0.015))  # 15 ms of work per tick, 10 ms budget
        t0 = s.clock.now()
        s.run(lambda fl: fl.clock.now() >= t0 + 2.5 or any(a.kind == "loop_overrun" for a in alerts))
        over = [a for a in alerts if a.kind == "loop_overrun"]
        assert over and "missed" in over[0].text and "100 Hz" in over[0].text, [a.kind for a in alerts]
    finally:
        s.shutdown()


class _Clock:
    realtime = True

    def __init__(self) -> None:
        self.t, self.missed = 0.0, 0

    def now(self) -> float:
        return self.t


class _Fleet:
    """What LoopRateMonitor reads of a fleet: its clock, tick count, tick period and alerts."""

    def __init__(self) -> None:
        self.clock, self.tick_count, self.dt = _Clock(), 0, 0.01
        self.alerts: list[tuple[str, str]] = []
        self.stats = type("S", (), {"p99_ms": staticmethod(lambda: 12.0)})()

    def alert(self, i, kind: str, text: str, severity: str = "warning") -> None:
        self.alerts.append((kind, text))

    def seconds(self, n: int, late: int, ticks: int = 100) -> None:
        """`n` seconds of ticks, `late` of every 100 late (spread evenly)."""
        for k in range(n * ticks):
            self.clock.t += self.dt
            self.tick_count += 1
            self.clock.missed += (k + 1) * late // ticks - k * late // ticks
            monitor(self)  # type: ignore[arg-type]


monitor = None


def test_the_loop_rate_monitor_alerts_repeats_at_most_every_30_s_and_says_when_it_is_on_time_again():
    global monitor
    from groundstation.safety.loop_rate import LoopRateMonitor

    monitor = LoopRateMonitor()
    f = _Fleet()
    f.seconds(2, 0)
    f.seconds(2, 10)  # 10 % late: no alert
    assert f.alerts == []
    f.seconds(2, 50)
    assert [k for k, _ in f.alerts] == ["loop_overrun"] and re.search(r"missed 5\d of its last 10\d", f.alerts[0][1])
    f.seconds(20, 60)
    assert [k for k, _ in f.alerts] == ["loop_overrun"]  # not every second
    f.seconds(15, 60)
    assert [k for k, _ in f.alerts] == ["loop_overrun", "loop_overrun"]  # again, 30 s after the first
    f.seconds(2, 3)
    assert f.alerts[-1][0] == "loop_rate_ok" and len(f.alerts) == 3
    f.clock.realtime = False  # a lockstep simulation runs flat out: never judged
    f.seconds(3, 100)
    assert len(f.alerts) == 3
