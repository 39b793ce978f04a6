"""Low battery while a higher-priority failsafe holds the drone (soak: battery drop on cf9 at
507.4 s, mocap dropout 0.1 s later): the battery alarm is still announced at once, the drone
takes no new work, and it becomes available again only with a good battery."""
from __future__ import annotations

from groundstation.loop.statemachine import State
from sim.config import FaultSpec
from tests.safety.harness import Rig, station_config


def test_battery_low_under_mocap_loss_is_announced_and_waits():
    r = Rig(station_config())
    try:
        r.hover_all()
        t0 = r.t
        r.world.inject(FaultSpec("mocap_dropout", "cf1", at=t0, duration=2.0, magnitude=1.0))
        r.world.inject(FaultSpec("battery_drop", "cf1", at=t0 + 0.3, duration=8.0, magnitude=0.8))
        r.run_for(1.5)
        assert r.hooks.owner[0] == "mocap_loss"
        t_low = r.monitor.first("battery_low", "cf1")
        assert t0 + 0.3 <= t_low <= t0 + 1.3, (t_low, t0)
        r.run_until(lambda fl: fl.states[0] == State.IDLE, 12)
        assert r.fleet.states[0] == State.IDLE
        assert "battery" in r.hooks.reasons[0]  # still low: no new work
        r.run_until(lambda fl: r.hooks.is_available("cf1"), 15)  # the drop is over: battery back above recover_v
        assert r.hooks.is_available("cf1") and r.t > t0 + 8.0
        assert not r.sim_events("crash"), r.sim_events("crash")
    finally:
        r.close()
