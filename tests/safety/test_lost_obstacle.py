"""A drone lost by radio still flies (the firmware holds, then levels it): flown drones must
avoid it although the station no longer commands it (soak: cf2 sent to cf9's event while
cf9 hovered there, lost; 0.244 m)."""
from __future__ import annotations

import numpy as np

from groundstation.loop.statemachine import State
from sim.config import FaultSpec
from tests.safety.harness import Rig, station_config


def test_flying_drone_avoids_a_radio_lost_one():
    r = Rig(station_config(2, starts=[[0.8, 2.0, 0.0], [1.5, 2.0, 0.0]]))
    try:
        r.hover_all()
        r.world.inject(FaultSpec("link_loss", "cf2", at=r.t, duration=1.5))
        r.run_for(0.05)
        assert r.fleet.states[1] == State.LOST
        r.fleet.goto(0, np.array([3.2, 2.0, 0.5]))  # straight through where cf2 hovers
        d_min = [np.inf]

        def watch(fl) -> bool:
            p = r.world.positions
            if (p[:, 2] > 0.1).all():
                d_min[0] = min(d_min[0], float(np.linalg.norm(p[0] - p[1])))
            return False

        r.run_until(watch, 4.0)
        assert not r.sim_events("crash"), r.sim_events("crash")
        assert d_min[0] > 0.25, d_min[0]  # without: 0.08 m, collided
    finally:
        r.close()
