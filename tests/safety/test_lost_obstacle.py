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


def test_crossing_drone_escapes_one_that_loses_its_link_mid_turn():
    """Soak, 10,000 events: cf1 and cf4 on crossing paths held each other off at 0.55 m; a 0.4 s
    link loss left cf1 on its last tilted setpoint (the firmware holds it 0.5 s), it sped up to
    1.4 m/s towards cf4, whose avoidance judged the pair 0.3 s ahead, where they had already
    passed: collision at 0.06 m. Same geometry here (without the fix: 0.072 m, collided)."""
    r = Rig(station_config(n=2, starts=[[4.5, 4.5, 0.0], [1.5, 4.5, 0.0]], size=(6.0, 6.0)))
    f, d_min, t_close, injected = r.fleet, [np.inf], [None], [False]
    try:
        r.hover_all()
        f.goto(0, np.array([4.35, 5.76, 1.0]))
        f.goto(1, np.array([0.24, 4.35, 1.0]))
        r.run_until(lambda fl: all(s == State.HOVERING for s in fl.states), 15)
        r.run_for(1.0)
        t0 = r.t
        f.goto(0, np.array([0.28, 2.0, 1.0]), source="operator")

        def watch(fl) -> None:
            p, now = r.world.positions, fl.clock.now()
            d = float(np.linalg.norm(p[0] - p[1]))
            if (p[:, 2] > 0.1).all():
                d_min[0] = min(d_min[0], d)
            if t_close[0] is None and d < 0.6 and now > t0 + 4.16:
                t_close[0] = now  # the pair holds each other off
            if not injected[0] and t_close[0] is not None and now >= t_close[0] + 0.36 - 1e-9:
                injected[0] = True
                r.world.inject(FaultSpec("link_loss", "cf1", at=now, duration=0.4))

        f.listeners.append(watch)
        r.run_until(lambda fl: fl.clock.now() >= t0 + 4.16, 6.0)
        f.goto(1, np.array([2.65, 0.96, 1.0]), source="operator")
        r.run_for(6.0)
        assert injected[0], "the pair never came within 0.6 m: the scenario changed"
        assert not r.sim_events("crash"), r.sim_events("crash")
        assert d_min[0] > 0.13, d_min[0]
    finally:
        r.close()
