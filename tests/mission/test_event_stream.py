"""The mission's event stream is drawn before flight and each event is made in the tick it
arrives (making 10,000 events took ~0.25 s: the first tick of a mission did it all, 8 ms for 300)."""
from __future__ import annotations

import dataclasses

import pytest

from groundstation.app.station import Station
from groundstation.dispatch import Event, poisson_events, poisson_stream
from groundstation.dispatch.poisson import EventStream
from groundstation.loop.statemachine import State
from tests.benchmarks.test_bench_mission import mission_config, start_mission


def test_stream_events_are_the_poisson_events(tmp_path):
    cfg = mission_config(tmp_path, 40)
    m = cfg.mission
    for service in ("fixed", "exponential"):
        s = poisson_stream(cfg.arena, m.events, 0.7, seed=9, count=40, service_time=2.0, service=service)
        assert s.events(12.5) == poisson_events(cfg.arena, m.events, 0.7, seed=9, count=40, start=12.5,
                                                service_time=2.0, service=service)
        assert [s.event(i, 3.0) for i in (0, 39)] == [e for e in poisson_events(
            cfg.arena, m.events, 0.7, seed=9, count=40, start=3.0, service_time=2.0, service=service)][::39]


@pytest.mark.timeout(300)
def test_mission_makes_each_event_when_it_arrives(tmp_path, monkeypatch):
    cfg = mission_config(tmp_path, 30)
    cfg = dataclasses.replace(cfg, station=dataclasses.replace(cfg.station, clock="lockstep"))
    made: list[str] = []
    real_event = EventStream.event

    def counting(self, i, start):
        made.append(f"p{i + 1}")
        return real_event(self, i, start)

    monkeypatch.setattr(EventStream, "event", counting)
    st = Station(cfg, "stream", bus=False, record=False, realtime=False)
    try:
        group = start_mission(st, offload=False)
        assert group.pending == 30 and not made  # drawn, none made yet
        t0 = st.clock.now()
        st.run(lambda f: st.clock.now() - t0 >= 12.0)
        start = group.started_at + cfg.mission.first_event
        made_in_flight = list(made)
        expected = poisson_events(cfg.arena, cfg.mission.events, cfg.mission.event_rate, seed=cfg.station.seed,
                                  count=30, start=start, service_time=cfg.mission.service_time,
                                  service=cfg.mission.service)
        arrived = [e for e in expected if e.arrival_time <= st.clock.now()]
        assert made_in_flight == [e.id for e in arrived] and group.pending == 30 - len(arrived)
        assert 2 <= len(arrived) < 30
        got = {e.id: e for e in group.events.values()}
        for e in arrived:  # the same events the old all-at-once stream made (status and UAVs aside)
            g = got.get(e.id)
            assert g is not None and (g.position, g.m, g.arrival_time) == (e.position, e.m, e.arrival_time)
        assert all(s in (State.HOVERING, State.FLYING) for s in st.fleet.states)
        assert isinstance(arrived[0], Event)
    finally:
        st.shutdown()
