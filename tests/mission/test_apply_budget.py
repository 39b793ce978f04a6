"""A paced loop carries a decision out over several ticks when it is large: at most
`APPLY_BUDGET` s of a tick go to a decision's actions (paths checked and packed, statuses
published), the rest waits for the next tick, and the mission is served as before. Here the
decisions are handed over a tick after they were asked for (as from the decision process of a
paced station; lockstep sim time would run ahead of a real process) and the budget is 0: one
action per tick."""
from __future__ import annotations

import pytest

from groundstation.app.station import Station
from groundstation.dispatch.events import FINAL
from groundstation.mission import group_system
from groundstation.mission.script import MissionScript
from tests.mission.test_mission_faults import BindingWatch, mission_config

pytestmark = pytest.mark.timeout(600)


class NextTick:
    """The inline decision maker, its result handed over at the next poll (as a process's is)."""

    def __init__(self, inner) -> None:
        self.inner, self.ready = inner, None

    def submit(self, d) -> None:
        self.inner.submit(d)
        self.ready = self.inner.poll()

    def poll(self):
        done, self.ready = self.ready, None
        return done

    def close(self) -> None:
        self.inner.close()


def test_a_decision_is_spread_over_ticks_and_the_mission_still_finishes(tmp_path, monkeypatch):
    monkeypatch.setattr(group_system, "APPLY_BUDGET", 0.0)
    st = Station(mission_config(tmp_path, [], events=12, rate=0.5), "demo.toml", bus=False, record=False)
    script = MissionScript(st)
    watch = BindingWatch(st, grace=40)  # the next decision waits for this one's last action
    per_tick: dict[int, int] = {}
    try:
        st.start()
        group = st.enable_group_system(False, progress=False)
        group.decisions = NextTick(group.decisions)  # type: ignore[assignment]
        fly, publish = group._fly, group._publish_event

        def count(fn):
            def wrapped(*a):
                per_tick[st.fleet.tick_count] = per_tick.get(st.fleet.tick_count, 0) + 1
                return fn(*a)
            return wrapped

        group._fly, group._publish_event = count(fly), count(publish)  # type: ignore[method-assign]
        st.fleet.listeners.extend([script, watch])
        st.run(lambda f: script.finished, max_time=420.0)
    finally:
        st.shutdown()
    events = list(st.group.events.values())
    assert script.phase == "done" and len(events) == 12 and all(e.status in FINAL for e in events), (
        st.stopped_by, st.clock.now(), [(e.id, e.status.value) for e in events], group._in_flight, group._applied)
    assert not watch.violations, watch.violations[:5]
    assert per_tick and max(per_tick.values()) == 1  # one action a tick with a budget of 0
    assert sum(per_tick.values()) > 12  # every event's statuses and paths went through
