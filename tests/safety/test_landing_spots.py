"""Failsafe landings choose spots the planner accepts (issue 16): clear of walls and obstacles by the
planner's clearances and of drones on the floor; when none is reachable, the drone holds and the
alert says so instead of landing on another drone (mocap loss, low battery, link loss)."""
from __future__ import annotations

import numpy as np

from groundstation.core.arena import Arena, Box
from groundstation.loop.statemachine import AIRBORNE, State
from groundstation.safety.landing import clear_spot, free_landing_spot
from sim.config import FaultSpec
from tests.safety.harness import Rig, station_config

WALL = 0.25  # the planner's default wall clearance ([mission.planner] wall_clearance)


def test_spots_keep_the_planner_clearances_from_walls_and_obstacles():
    arena = Arena(size=[4.0, 4.0], resolution=0.1, obstacles=[Box(min=[1.0, 1.6], max=[1.4, 2.4])])
    occupied = [[0.75, 0.55]]
    p = free_landing_spot([0.5, 0.5], occupied, 0.6, arena, wall_clearance=WALL, obstacle_clearance=0.25)
    assert p is not None and np.all(p >= WALL - 1e-9) and np.all(p <= 4.0 - WALL + 1e-9), p
    assert np.linalg.norm(p - occupied[0]) >= 0.6
    q = free_landing_spot([1.2, 2.0], [], 0.6, arena, wall_clearance=WALL, obstacle_clearance=0.25)  # on the box
    assert q is not None and not arena.in_obstacle(q, 0.25), q
    # without clearances the nearest ring point next to the corner is 0.15 m from the wall (the old choice)
    old = free_landing_spot([0.5, 0.5], occupied, 0.6, arena)
    assert old is not None and old.min() < WALL


def test_no_spot_is_none_not_the_candidate():
    arena = Arena(size=[1.3, 1.3], resolution=0.1)
    assert free_landing_spot([0.65, 0.65], [[0.65, 0.65]], 0.6, arena, wall_clearance=WALL) is None


def _near_the_wall(r: Rig) -> np.ndarray:
    """cf2 rests 0.29 m from cf1's home, which is 0.5 m from two walls (as in config/demo.toml);
    cf1 takes off and hovers above its home. Returns cf2's floor xy."""
    f = r.fleet
    r.run_for(0.2)
    f.takeoff(0)
    r.run_until(lambda fl: fl.states[0] == State.HOVERING, 10)
    r.run_for(0.5)
    return r.world.positions[1, :2].copy()


def test_mocap_loss_above_a_drone_near_the_walls_lands_on_a_spot_the_planner_accepts():
    # config/demo.toml's grid (0.05 m): the planner snaps a goal at most 0.1 m, so the old spot 0.15 m
    # from the wall was refused and the failsafe landed in place, onto cf2
    r = Rig(station_config(n=2, starts=[[0.5, 0.5, 0.0], [0.78, 0.6, 0.0]],
                           arena={"size": [4.0, 4.0], "resolution": 0.05}))
    try:
        below = _near_the_wall(r)
        assert np.linalg.norm(r.world.positions[0, :2] - below) < 0.35  # right next to it, above
        r.world.inject(FaultSpec("mocap_dropout", "cf1", at=r.t, duration=3.0, magnitude=1.0))
        r.run_until(lambda fl: fl.states[0] == State.IDLE, 20)
        assert r.fleet.states[0] == State.IDLE, r.monitor.kinds("cf1")
        landed = r.world.positions[0, :2]
        assert np.linalg.norm(landed - below) >= 0.5, (landed, below)  # not onto cf2
        assert np.all(landed > 0.2) and np.all(landed < 3.8), landed  # the spot was inside the planner's walls
        assert not r.sim_events("crash"), r.sim_events("crash")
        texts = [a.text for a in r.monitor.alerts if a.drone == "cf1" and a.kind == "mocap_lost"]
        assert texts and "clear of it" in texts[0] and "holding" not in texts[0], texts
    finally:
        r.close()


def test_with_no_reachable_spot_every_landing_failsafe_holds_and_says_so():
    """A 1.3 m arena: cf2 rests in the middle, and no point inside the planner's walls is 0.6 m from
    it. cf1 hovers right above cf2 and loses mocap, then its radio link, then its battery sags:
    each failsafe holds it in the air and says why; none lands it onto cf2."""
    r = Rig(station_config(n=2, size=(1.3, 1.3), starts=[[0.3, 0.3, 0.0], [0.65, 0.65, 0.0]]))
    f = r.fleet
    try:
        r.run_for(0.2)
        f.takeoff(0)
        r.run_until(lambda fl: fl.states[0] == State.HOVERING, 10)
        f.goto(0, np.array([0.65, 0.6, 0.7]))
        r.run_until(lambda fl: fl.states[0] == State.HOVERING and np.linalg.norm(r.world.positions[0, :2] - [0.65, 0.6])
                    < 0.08, 15)
        r.run_for(1.5)  # hovering steadily (the dead reckoning learns the hover thrust meanwhile)
        assert clear_spot(f, 0, r.world.positions[0, :2]) is None
        zs: list[float] = []
        f.listeners.append(lambda fl: zs.append(float(r.world.positions[0, 2])))

        def said(prefix: str, text: str) -> bool:
            return any(text in a.text for a in r.monitor.alerts if a.drone == "cf1" and a.kind.startswith(prefix))

        # mocap loss: hold on the estimate, then (mocap back) hand it to the operator, still holding
        r.world.inject(FaultSpec("mocap_dropout", "cf1", at=r.t, duration=1.5, magnitude=1.0))
        r.run_for(2.0)
        assert said("mocap_lost", "no landing spot clear of it is reachable: holding"), r.monitor.alerts
        assert said("mocap_recovered", "handed to the operator")
        assert f.states[0] in AIRBORNE and f.authority.holder(0) in (None, "operator")
        # link loss: back in the air, held at its height and handed over
        r.world.inject(FaultSpec("link_loss", "cf1", at=r.t, duration=0.6))
        r.run_until(lambda fl: fl.states[0] == State.LOST, 2)
        r.run_until(lambda fl: fl.states[0] not in (State.LOST, State.IDLE), 3)
        r.run_for(1.0)
        assert said("link_restored", "no landing spot clear of it is reachable: holding"), r.monitor.alerts
        assert f.states[0] in AIRBORNE and f.authority.holder(0) in (None, "operator")
        # low battery: no spot to return to and a drone below: holding, looking again
        r.world.inject(FaultSpec("battery_drop", "cf1", at=r.t, magnitude=0.6))
        r.run_until(lambda fl: said("battery_low", "holding"), 5)
        r.run_for(1.0)
        assert said("battery_low", "no landing spot clear of the drones on the floor is reachable"), r.monitor.alerts
        assert f.states[0] in AIRBORNE
        assert min(zs) > 0.3  # never came down onto cf2 (0.7 m flight height)
        assert not r.sim_events("crash"), r.sim_events("crash")
    finally:
        r.close()


def test_the_station_lands_everyone_at_shutdown_clear_of_a_wreck_below():
    """The 300-event soak's collision (seed 1): cf3 crashed onto the floor at 43.4 s; at the end
    cf1 hovered at its coverage spot 0.09 m beside the wreck, 1 m up, and the station's shutdown
    landed it straight down onto cf3. The shutdown lands it at the nearest clear spot instead;
    a drone with a free floor below still lands straight down."""
    r = Rig(station_config(n=3, starts=[[1.0, 1.0, 0.0], [2.0, 1.0, 0.0], [3.0, 3.0, 0.0]]))
    f = r.fleet
    closed = False
    try:
        r.hover_all()
        r.world.inject(FaultSpec("motor_failure", "cf2", at=r.t, duration=5.0, magnitude=1.0, motor=1))
        r.run_until(lambda fl: fl.states[1] == State.EMERGENCY and r.world.positions[1, 2] < 0.02, 10)
        r.run_for(1.0)
        wreck = r.world.positions[1].copy()
        assert f.states[1] == State.EMERGENCY and wreck[2] < 0.02, (f.states[1], wreck)
        f.goto(0, np.array([wreck[0] + 0.06, wreck[1] + 0.06, 1.0]))
        r.run_until(lambda fl: fl.states[0] == State.HOVERING
                    and np.linalg.norm(r.world.positions[0, :2] - wreck[:2] - 0.06) < 0.03, 15)
        assert np.linalg.norm(r.world.positions[0, :2] - wreck[:2]) < 0.12  # right above the wreck
        still = r.world.positions[2, :2].copy()
        r.close()
        closed = True
        assert f.states[0] == State.IDLE and f.states[2] == State.IDLE, f.states
        landed = r.world.positions[0]
        assert landed[2] < 0.05 and np.linalg.norm(landed[:2] - wreck[:2]) >= 0.5, (landed, wreck)
        assert np.linalg.norm(r.world.positions[2, :2] - still) < 0.1  # nothing below: straight down
        assert not [a for a in r.sim_events("crash") if "collided" in a.text], r.sim_events("crash")
    finally:
        if not closed:
            r.close()


def test_a_drone_landing_below_counts_as_on_the_floor_where_it_lands():
    """The 1,000-event soak's collision at the station's shutdown: cf2 hovered 0.6 m above cf9,
    which was landing; every drone was told to land, cf2 straight down (the floor below was
    still free) onto cf9. A landing drone now occupies its landing spot."""
    from groundstation.safety.landing import floor_free_below, land_clear

    r = Rig(station_config(n=2, starts=[[1.0, 1.0, 0.0], [2.5, 1.0, 0.0]]))
    f = r.fleet
    try:
        r.run_for(0.2)
        f.takeoff(0)
        f.takeoff(1)
        r.run_until(lambda fl: all(s == State.HOVERING for s in fl.states), 10)
        f.goto(1, np.array([1.0, 1.02, 1.2]))  # right above cf1, 0.7 m higher
        r.run_until(lambda fl: fl.states[1] == State.HOVERING and np.linalg.norm(r.world.positions[1, :2] - [1.0, 1.02])
                    < 0.08, 20)
        f.land(0)  # cf1 comes down below it
        r.run_for(0.2)
        assert f.states[0] == State.LANDING
        assert not floor_free_below(f, 1, f.position(1)[:2])
        assert "landing at" in land_clear(f, 1)
        r.run_until(lambda fl: all(s == State.IDLE for s in fl.states), 30)
        p = r.world.positions
        assert np.linalg.norm(p[0, :2] - p[1, :2]) >= f.cfg.separation - 0.1, p
        assert not r.sim_events("crash"), r.sim_events("crash")
    finally:
        r.close()


def test_mocap_back_during_a_blind_landing_lands_from_where_the_drone_is():
    """The 10,000-event soak's cf6: it landed on a dead-reckoned estimate that a gust or drift had
    made wrong by 0.5 m; mocap came back during the descent and the landing went on to the old
    spot, the drone sliding along the floor into a drone lying there. The landing is now planned
    again from where mocap sees the drone: straight down there."""
    r = Rig(station_config(n=1, starts=[[2.0, 2.0, 0.0]], arena={"size": [5.0, 5.0], "resolution": 0.1}))
    f = r.fleet
    try:
        r.hover_all()
        t0 = r.t
        r.world.inject(FaultSpec("mocap_dropout", "cf1", at=t0, duration=2.0, magnitude=1.0))
        r.world.inject(FaultSpec("gust", "cf1", at=t0 + 0.2, duration=1.4, magnitude=3.0, direction=(1.0, 0.0, 0.0)))
        r.run_until(lambda fl: r.t >= t0 + 2.0 and fl.estimate.pose_age[0] < 0.05, 10)  # mocap is back
        assert f.states[0] == State.LANDING, r.monitor.kinds("cf1")
        back = r.world.positions[0].copy()
        r.run_until(lambda fl: fl.states[0] == State.IDLE, 20)
        landed = r.world.positions[0]
        assert f.states[0] == State.IDLE and not r.sim_events("crash"), r.sim_events("crash")
        assert back[2] > 0.15 and np.linalg.norm(back[:2] - [2.0, 2.0]) > 0.5, back  # pushed far off, still up
        assert np.linalg.norm(landed[:2] - back[:2]) < 0.12, (back, landed)  # straight down, no slide back
        assert "mocap_recovered" in r.monitor.kinds("cf1")
    finally:
        r.close()


def test_link_back_while_mocap_is_still_lost_takes_the_drone_over_in_the_air():
    """The 10,000-event soak's cf2: link and mocap lost together; the link came back while mocap
    was still out, the station read the height from a valid estimate only, took the drone for
    landed, left it idle, and the firmware cut its motors at 1.07 m. The coasting estimate's
    height now counts: the drone is taken over and landed under control."""
    r = Rig(station_config(n=1, starts=[[2.0, 2.0, 0.0]], arena={"size": [5.0, 5.0], "resolution": 0.1}))
    f = r.fleet
    try:
        r.hover_all()
        r.world.inject(FaultSpec("mocap_dropout", "cf1", at=r.t, duration=2.5, magnitude=1.0))
        r.world.inject(FaultSpec("link_loss", "cf1", at=r.t, duration=0.9))
        r.run_until(lambda fl: "link_restored" in r.monitor.kinds("cf1"), 5)
        assert not f.estimate.valid[0]  # mocap still out when the link came back
        r.run_for(0.1)
        assert f.states[0] != State.IDLE, r.monitor.kinds("cf1")  # taken over in the air
        r.run_until(lambda fl: fl.states[0] == State.IDLE, 20)
        assert f.states[0] == State.IDLE and r.world.positions[0, 2] < 0.05
        assert not r.sim_events("crash"), r.sim_events("crash")
    finally:
        r.close()
