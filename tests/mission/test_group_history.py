"""The group system's index of open events: what the loop asks every tick (is the mission
finished, how many events are final, which are queued or in progress) never scans the
history of every event, which grows without bound in a long run (the 10,000-event soak
did not end); the index always agrees with the history."""
from __future__ import annotations

from groundstation.app.commands.soak import SoakConfig, run_soak
from groundstation.dispatch.events import FINAL, EventState
from groundstation.mission.group_system import GroupSystem


class CountingHistory(dict):
    """A history that counts the scans of all its events."""

    scans = 0

    def values(self):
        CountingHistory.scans += 1
        return super().values()

    def items(self):
        CountingHistory.scans += 1
        return super().items()

    def keys(self):
        CountingHistory.scans += 1
        return super().keys()

    def __iter__(self):
        CountingHistory.scans += 1
        return super().__iter__()


def index_agrees(g: GroupSystem) -> bool:
    events = list(dict.values(g.history))  # not counted
    return (g.final_count == sum(e.status in FINAL for e in events)
            and all(dict(g.in_status(s)) == {e.id: e for e in events if e.status is s}
                    for s in (EventState.QUEUED, EventState.ASSIGNED, EventState.IN_SERVICE))
            and g.finished == (not g.pending and not g._arrived and not g._in_flight
                               and all(e.status in FINAL for e in events)))


def test_no_tick_scans_the_history_and_the_index_agrees_with_it(monkeypatch):
    groups: list[GroupSystem] = []
    checks: list[bool] = []
    init, publish = GroupSystem.__init__, GroupSystem._publish_event

    def counted_init(self, *args, **kwargs):
        init(self, *args, **kwargs)
        self.history = CountingHistory()
        groups.append(self)

    def checked_publish(self, ev, t):
        publish(self, ev, t)
        checks.append(index_agrees(self))

    monkeypatch.setattr(GroupSystem, "__init__", counted_init)
    monkeypatch.setattr(GroupSystem, "_publish_event", checked_publish)
    CountingHistory.scans = 0
    r = run_soak(SoakConfig(drones=4, events=12, rate=2.0, fault_interval=3.0, motor_failures=0, size=4.0, seed=3))
    (g,) = groups
    assert r.pending == 0 and r.served + sum(r.failed.values()) == 12
    assert r.ticks > 300
    # the soak's summary reads the history a few times at the end; the ticks never do
    assert CountingHistory.scans <= 4, CountingHistory.scans
    assert len(checks) >= 3 * 12 and all(checks)
    assert g.finished and g.final_count == 12 and not any(g.in_status(s) for s in EventState if s not in FINAL)
