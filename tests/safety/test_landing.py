"""Landing clear of drones on the floor: the pure spot chooser and the battery failsafe."""
from __future__ import annotations

import numpy as np

from groundstation.core.arena import Arena
from groundstation.loop.statemachine import State
from groundstation.safety.landing import free_landing_spot
from sim.config import FaultSpec
from tests.safety.harness import Rig, station_config


def test_free_spot_is_the_candidate_when_clear_and_nearest_free_point_otherwise():
    arena = Arena(size=[4.0, 4.0], resolution=0.1)
    assert np.allclose(free_landing_spot([1.0, 1.0], np.zeros((0, 2)), 0.6, arena), [1.0, 1.0])
    assert np.allclose(free_landing_spot([1.0, 1.0], [[3.0, 3.0]], 0.6, arena), [1.0, 1.0])
    p = free_landing_spot([1.0, 1.0], [[1.0, 1.1], [1.5, 1.0]], 0.6, arena)
    assert np.linalg.norm(np.array([[1.0, 1.1], [1.5, 1.0]]) - p, axis=1).min() >= 0.6
    assert np.linalg.norm(p - [1.0, 1.0]) < 1.0
    q = free_landing_spot([0.05, 0.05], [[0.3, 0.3]], 0.6, arena)  # stays inside the arena
    assert np.all(q >= 0) and np.all(q <= 4) and np.linalg.norm(q - [0.3, 0.3]) >= 0.6


def test_critical_battery_over_a_wreck_lands_clear_of_it():
    r = Rig(station_config())
    try:
        r.hover_all()
        r.fleet.estop(1)  # cf2 falls: a wreck on the floor
        r.run_for(2.0)
        assert r.fleet.states[1] == State.EMERGENCY and r.world.positions[1, 2] < 0.05
        wreck = r.world.positions[1, :2].copy()
        r.fleet.goto(0, np.array([wreck[0], wreck[1], 1.0]))
        r.run_until(lambda fl: np.linalg.norm(r.world.positions[0, :2] - wreck) < 0.05, 15)
        r.world.inject(FaultSpec("battery_drop", "cf1", at=r.t, magnitude=0.9))
        r.run_until(lambda fl: fl.states[0] == State.IDLE, 20)
        assert r.fleet.states[0] == State.IDLE
        landed = r.world.positions[0, :2]
        assert np.linalg.norm(landed - wreck) >= 0.55, (landed, wreck)
    finally:
        r.close()


def _over_a_landed_drone(r: Rig) -> np.ndarray:
    """cf2 lands and stays idle on the floor; cf1 hovers 0.6 m right above it. Returns cf2's xy."""
    r.hover_all()
    r.fleet.land(1)
    r.run_until(lambda fl: fl.states[1] == State.IDLE, 10)
    assert r.fleet.states[1] == State.IDLE
    below = r.world.positions[1, :2].copy()
    r.fleet.goto(0, np.array([below[0] + 0.03, below[1], 0.6]))
    r.run_until(lambda fl: fl.states[0] == State.HOVERING and np.linalg.norm(r.world.positions[0, :2] - below) < 0.06, 15)
    r.run_for(1.0)
    return below


def test_mocap_loss_over_a_landed_drone_lands_clear_of_it():
    r = Rig(station_config())
    try:
        below = _over_a_landed_drone(r)
        r.world.inject(FaultSpec("mocap_dropout", "cf1", at=r.t, duration=2.0, magnitude=1.0))
        r.run_until(lambda fl: fl.states[0] == State.IDLE, 15)
        assert r.fleet.states[0] == State.IDLE and "mocap_lost" in r.monitor.kinds("cf1")
        assert not r.sim_events("crash"), r.sim_events("crash")
        assert np.linalg.norm(r.world.positions[0, :2] - below) >= 0.5, (r.world.positions[0], below)
    finally:
        r.close()


def test_link_loss_over_a_landed_drone_lands_clear_of_it():
    r = Rig(station_config())
    try:
        below = _over_a_landed_drone(r)
        r.world.inject(FaultSpec("link_loss", "cf1", at=r.t, duration=1.0))
        r.run_until(lambda fl: fl.states[0] == State.LOST, 2)
        r.run_until(lambda fl: fl.states[0] not in (State.LOST, State.IDLE), 3)  # back: a fresh command
        r.run_until(lambda fl: fl.states[0] == State.IDLE, 15)
        assert r.fleet.states[0] == State.IDLE and "link_restored" in r.monitor.kinds("cf1")
        assert not r.sim_events("crash"), r.sim_events("crash")
        assert r.world.positions[0, 2] < 0.05
        assert np.linalg.norm(r.world.positions[0, :2] - below) >= 0.5, (r.world.positions[0], below)
        assert "cf1" in r.available  # usable again once landed
    finally:
        r.close()


def test_candidate_chunks_are_the_candidates_in_order_a_few_rings_at_a_time():
    from groundstation.core.arena import Box
    from groundstation.safety.landing import candidate_chunks, landing_candidates

    rng = np.random.default_rng(4)
    arena = Arena(size=[6.0, 5.0], resolution=0.1, obstacles=[Box(min=[2.0, 2.0], max=[2.6, 3.0])])
    for _ in range(60):
        c = rng.random(2) * [6.0, 5.0]
        occ = rng.random((int(rng.integers(0, 15)), 2)) * [6.0, 5.0]
        chunks = list(candidate_chunks(c, occ, 0.5, arena, wall_clearance=0.25, obstacle_clearance=0.2))
        full = landing_candidates(c, occ, 0.5, arena, wall_clearance=0.25, obstacle_clearance=0.2)
        assert len(chunks) <= 4 and all(len(ch) for ch in chunks)
        assert np.array_equal(np.vstack(chunks) if chunks else np.empty((0, 2)), full)
        d = np.linalg.norm(full - c, axis=1)
        assert np.all(np.diff(d) > -1e-9)  # nearest first
        if len(occ) and len(full):
            assert np.linalg.norm(full[:, None] - occ[None], axis=-1).min() >= 0.5 - 1e-9
        assert np.all((full >= 0.25 - 1e-9) & (full <= np.array([6.0, 5.0]) - 0.25 + 1e-9))
        assert not np.asarray(arena.in_obstacle(full, 0.2)).any()
