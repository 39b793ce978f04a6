"""The product's mission under faults: `config/demo.toml`'s station, group system and
failsafes together, with one fault of each kind (and three faults on three drones) in the
middle of the event stream. Every event is served or failed with a reason, at most two
fail, the mission finishes (every drone down) well inside its time limit, and no event is
ever bound to a drone that a failsafe or the operator holds."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from groundstation.app.config import load_config
from groundstation.app.station import Station
from groundstation.dispatch.events import FINAL, EventState
from groundstation.loop.statemachine import AIRBORNE
from groundstation.mission.script import MissionScript
from sim.config import FaultSpec

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.timeout(900)

FAULTS = {
    "battery_drop": [FaultSpec("battery_drop", "cf1", at=22.0, magnitude=0.6)],
    "mocap_dropout": [FaultSpec("mocap_dropout", "cf3", at=20.0, duration=2.0)],
    "link_loss": [FaultSpec("link_loss", "cf2", at=20.0, duration=3.0)],
    "motor_failure": [FaultSpec("motor_failure", "cf4", at=20.0, magnitude=1.0, motor=2)],
    "gust": [FaultSpec("gust", "cf1", at=18.0, duration=3.0, magnitude=2.0, direction=(0.0, 1.0, 0.0))],
    "three_on_three": [FaultSpec("gust", "cf1", at=16.0, duration=3.0, magnitude=2.0, direction=(1.0, 0.0, 0.0)),
                       FaultSpec("battery_drop", "cf2", at=20.0, magnitude=0.6),
                       FaultSpec("link_loss", "cf3", at=24.0, duration=3.0)],
}


def mission_config(tmp_path, faults, events: int = 24, rate: float = 0.5):
    cfg = load_config(ROOT / "config" / "demo.toml")
    return dataclasses.replace(
        cfg,
        mission=dataclasses.replace(cfg.mission, event_count=events, event_rate=rate),
        sim=dataclasses.replace(cfg.sim, faults=list(faults)),
        recording=dataclasses.replace(cfg.recording, enabled=False, folder=str(tmp_path)),
        station=dataclasses.replace(cfg.station, max_duration=400.0))


class BindingWatch:
    """Every tick: an event in progress is bound only to drones the mission may command."""

    def __init__(self, station: Station, grace: int = 1) -> None:
        self.station, self.grace = station, grace  # ticks an event may stay bound after the change
        self.violations: list[str] = []
        self.ticks_bound_away: dict[tuple[str, int], int] = {}

    def __call__(self, fleet) -> None:
        g = self.station.group
        if g is None:
            return
        for ev in g.history.values():
            if ev.status in FINAL or ev.status is EventState.QUEUED:
                continue
            for u in ev.uavs:
                if not fleet.authority.may(u, "mission") or fleet.states[u] not in AIRBORNE:
                    key = (ev.id, u)
                    self.ticks_bound_away[key] = self.ticks_bound_away.get(key, 0) + 1
                    if self.ticks_bound_away[key] > self.grace:  # the decision after the change must drop it
                        self.violations.append(f"{ev.id} bound to {fleet.names[u]} "
                                               f"({fleet.states[u].value}, held by {fleet.authority.holder(u)})")


def fly_mission(cfg):
    st = Station(cfg, "demo.toml", bus=False, record=False)
    script = MissionScript(st)
    watch = BindingWatch(st)
    try:
        st.start()
        st.enable_group_system(False, progress=False)
        st.fleet.listeners.extend([script, watch])
        st.run(lambda f: script.finished, max_time=420.0)
        return st, script, watch
    finally:
        st.shutdown()


@pytest.mark.parametrize("name", list(FAULTS))
def test_the_mission_finishes_under_each_fault(tmp_path, name):
    st, script, watch = fly_mission(mission_config(tmp_path, FAULTS[name]))
    events = list(st.group.events.values())
    failed = [e for e in events if e.status is EventState.FAILED]
    assert script.phase == "done", (script.phase, st.stopped_by)
    assert st.stopped_by == ""
    assert len(events) == 24 and all(e.status in FINAL for e in events)
    assert len(failed) <= 2, [(e.id, e.reason) for e in failed]
    assert all(e.reason for e in failed)
    assert not watch.violations, watch.violations[:5]
    assert not any(s in AIRBORNE for s in st.fleet.states)
    assert np.all(st.group.waiting_times() >= 0)
