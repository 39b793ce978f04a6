"""A short soak (every event served or failed with a reason, every fault answered) and the
MCAP recording of a faulted run holding every failsafe alert."""
from __future__ import annotations

import numpy as np
import pytest

from groundstation.app.commands.soak import SoakConfig, run_soak
from groundstation.bus import messages as msg
from groundstation.core.errors import UserError
from groundstation.loop.statemachine import State
from groundstation.recording.reader import read_messages
from sim.config import FaultSpec
from tests.safety.harness import Rig, station_config


def test_short_soak_with_faults():
    r = run_soak(SoakConfig(drones=4, events=24, rate=2.0, fault_interval=3.0, motor_failures=1, size=4.0, seed=3))
    print(r.summary())
    assert r.pending == 0 and r.served + sum(r.failed.values()) == r.events
    assert r.served >= 18
    assert sum(r.faults.values()) >= 3 and r.handled == r.needing_reaction, r.unhandled
    assert r.collisions == 0 and r.uncommanded_ticks == 0
    assert r.min_separation > 0.15


def test_recording_of_a_faulted_run_holds_every_failsafe_alert(tmp_path):
    rig = Rig(station_config(recording=str(tmp_path), obstacles=[{"min": [1.6, 1.6], "max": [2.4, 2.4]}]), record=True)
    try:
        rig.hover_all()
        w, f = rig.world, rig.fleet
        w.inject(FaultSpec("mocap_dropout", "cf1", at=rig.t, magnitude=1.0))
        w.inject(FaultSpec("motor_failure", "cf3", at=rig.t + 0.5, magnitude=1.0))
        with pytest.raises(UserError, match="geofence"):  # straight through the obstacle: refused, alerted
            f.fly_path(1, np.array([f.estimate.position[1], [2.0, 3.0, 0.5]]))
        rig.run_for(1.0)
        w.inject(FaultSpec("battery_drop", "cf2", at=rig.t, magnitude=0.6))
        rig.run_until(lambda fl: all(s in (State.IDLE, State.EMERGENCY) for s in fl.states), 20)
        fired = list(rig.hooks.fired)
    finally:
        rig.close()
    kinds = {x.kind for x in fired}
    assert {"mocap_lost", "mocap_land", "geofence", "battery_low"} <= kinds, kinds
    path = next(tmp_path.glob("*.mcap"))
    recorded = [msg.decode(msg.Alert, p) for _, _, p in read_messages(path, {"gs/alerts"})]
    keys = {(a.drone, a.kind, round(a.t, 3)) for a in recorded}
    missing = [x for x in fired if (x.drone, x.kind, round(x.t, 3)) not in keys]
    assert not missing, missing
    assert any(a.kind in ("motor_fault", "crash_detected") and a.drone == "cf3" for a in recorded)
