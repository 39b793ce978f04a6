"""Experiment runner: kinematics, placements, determinism, every event served, hand-checked waits."""
import math

import numpy as np
import pytest

from groundstation.app.commands.experiment import format_run
from groundstation.core.arena import Arena, Box
from groundstation.core.errors import UserError
from groundstation.coverage import EventClass, FleetSpec, Scenario, load_scenario
from groundstation.mission.experiment import (
    STRATEGIES,
    ExperimentConfig,
    Kinematics,
    classic_scenario,
    clear_points,
    default_start,
    grid_homes,
    lattice,
    run_experiment,
)
from groundstation.planning import PlannerConfig, PlanningGrid
from tests.experiment.helpers import SCENARIOS, small_scenario


def test_kinematics_interpolates_exactly_along_the_polyline():
    kin = Kinematics(np.array([[0.0, 0.0, 1.0], [5.0, 5.0, 1.0]]), np.array([2.0, 1.0]))
    kin.fly(0, np.array([[0.0, 0.0, 1.0], [3.0, 0.0, 1.0], [3.0, 4.0, 1.0]]), t=1.0)
    assert kin.end_times()[0] == pytest.approx(1.0 + 7.0 / 2.0) and kin.end_times()[1] == math.inf
    kin.advance(2.0)                       # 2 m flown: on the first leg
    np.testing.assert_allclose(kin.pos[0], [2.0, 0.0, 1.0], atol=1e-12)
    kin.advance(3.0)                       # 4 m flown: 1 m up the second leg
    np.testing.assert_allclose(kin.pos[0], [3.0, 1.0, 1.0], atol=1e-12)
    kin.fly(1, np.array([[6.0, 5.0, 1.0]]), t=3.0)     # a longer path pads the arrays
    kin.advance(4.5)
    np.testing.assert_allclose(kin.pos[0], [3.0, 4.0, 1.0], atol=0)   # exactly the end
    np.testing.assert_allclose(kin.pos[1], [6.0, 5.0, 1.0], atol=0)
    assert not kin.moving.any()
    assert kin.flown == pytest.approx([7.0, 1.0], abs=1e-12)
    kin.fly(0, np.array([[3.0, 0.0, 1.0]]), t=5.0)     # redirected half way: flown counts the part flown
    kin.advance(6.0)
    kin.fly(0, np.array([[3.0, 4.0, 1.0]]), t=6.0)
    kin.advance(10.0)
    assert kin.flown[0] == pytest.approx(7.0 + 2.0 + 2.0, abs=1e-12)


def test_lattice_is_uniform_and_fits_the_arena():
    sq = lattice([10.0, 10.0], 3)
    assert sorted(map(tuple, sq.round(9))) == [(2.5, 2.5), (5.0, 7.5), (7.5, 2.5)]
    lab = lattice([6.0, 4.0], 4)
    assert sorted(map(tuple, lab)) == [(1.5, 1.0), (1.5, 3.0), (4.5, 1.0), (4.5, 3.0)]
    np.testing.assert_allclose(lattice([4.0, 2.0], 1), [[2.0, 1.0]])
    cube = lattice([4.0, 4.0, 2.0], 8)
    assert cube.shape == (8, 3) and len({tuple(p) for p in cube}) == 8
    assert np.all((cube > 0) & (cube < [4.0, 4.0, 2.0]))


def test_placements_avoid_obstacles_and_homes_are_assigned_by_travel_time():
    arena = Arena([6.0, 4.0], 0.1, [Box([2.9, 0.0], [3.1, 2.8])])
    grid = PlanningGrid(arena)
    pts = clear_points(grid, [[3.0, 1.0], [1.0, 1.0]])
    z = grid.config.altitude
    assert grid.point_clear(pts).all() and pts[1].tolist() == [1.0, 1.0, z]
    free = arena.centres[grid.free.ravel()]       # the point in the wall moved to the nearest free cell
    nearest = np.min(np.linalg.norm(free - [3.0, 1.0], axis=1))
    assert np.linalg.norm(pts[0, :2] - [3.0, 1.0]) == pytest.approx(nearest) and pts[0, 2] == z
    start = clear_points(grid, [[5.9 - 0.1 * i, 0.5] for i in range(4)])   # all start in the right half
    homes = grid_homes(grid, start, np.ones(4))
    assert sorted(map(tuple, homes[:, :2].round(6))) == [(1.5, 1.0), (1.5, 3.0), (4.5, 1.0), (4.5, 3.0)]
    assert homes[0, 0] == 4.5 and homes[3, 0] == 1.5    # the right-most start keeps a right-hand point
    row = default_start([10.0, 10.0], 3)
    np.testing.assert_allclose(row, [[0.5, 0.5], [1.0, 0.5], [1.5, 0.5]])
    assert default_start([1.6, 3.0], 4).tolist() == [[0.5, 0.5], [1.0, 0.5], [0.5, 1.0], [1.0, 1.0]]


def test_classic_scenario_treats_every_class_as_m_1():
    sc = load_scenario(SCENARIOS / "lab-with-wall.toml")
    cl = classic_scenario(sc)
    assert [e.m for e in cl.events] == [1, 1] and [e.m for e in sc.events] == [1, 2]
    assert [(e.rate, e.density, e.mean) for e in cl.events] == [(e.rate, e.density, e.mean) for e in sc.events]


def test_every_strategy_serves_every_event_and_runs_are_identical(tmp_path):
    sc = small_scenario()
    cfg = ExperimentConfig(events=16, seed=11, rate=0.2, service=2.0, coverage_restarts=4)
    a = run_experiment(sc, cfg, cache_dir=tmp_path / "a")
    b = run_experiment(sc, cfg, cache_dir=tmp_path / "b")      # fresh cache: everything recomputed
    c = run_experiment(sc, cfg, cache_dir=tmp_path / "a")      # cached coverage tables
    assert a.to_dict() == b.to_dict() == c.to_dict()
    assert [r.name for r in a.results] == list(STRATEGIES)
    for r in a.results:
        assert r.served == 16 and r.failed == 0 and not r.reasons, r.name
        assert len(r.waiting) == 16 and np.all(np.isfinite(r.waiting)) and np.all(r.waiting > 0)
        assert r.p95 >= r.mean > 0 and r.flown > 0
        assert set(r.by_m) == {1, 2}
    # all strategies met the same stream
    assert len({tuple(e.arrival_time for e in a.stream)}) == 1 and a.stream[0].arrival_time >= a.first_event
    d = run_experiment(sc, ExperimentConfig(events=16, seed=12, rate=0.2, service=2.0, strategies=("start",)),
                       cache_dir=tmp_path / "a")
    assert [e.position for e in d.stream] != [e.position for e in a.stream]
    assert d.results[0].mean != a.results[-1].mean


def test_waiting_time_is_the_travel_time_from_home_for_one_parked_uav(tmp_path):
    arena = Arena([8.0, 6.0], 0.1)
    sc = Scenario(arena, [EventClass(m=1, rate=1.0, density="uniform")],
                  FleetSpec(n=1, speed=[0.8], start=[[1.0, 1.0]]))
    planner = PlannerConfig(wall_clearance=0.0)      # every event point is flyable: no snapping
    res = run_experiment(sc, ExperimentConfig(events=12, seed=3, rate=0.002, service=1.0, strategies=("start",),
                                              planner=planner), cache_dir=tmp_path)
    r = res.results[0]
    assert r.served == 12
    d = np.array([np.linalg.norm(np.array(e.position) - [1.0, 1.0]) for e in res.stream])
    back = np.array([e.arrival_time for e in res.stream])
    # no obstacles: the path is the straight line; the UAV is home again before the next event
    # whenever the gap exceeds out + service + back
    home = np.r_[True, np.diff(back) > 2 * d[:-1] / 0.8 + 1.0 + 1e-6]
    assert home.sum() >= 10
    np.testing.assert_allclose(r.waiting[home], d[home] / 0.8, rtol=0, atol=1e-9)
    assert np.all(r.waiting >= d / 0.8 - 1e-9)


def test_multiclass_beats_parked_at_start_on_the_shipped_pairs_scenario(tmp_path):
    sc = load_scenario(SCENARIOS / "square-3-uavs-pairs.toml")
    res = run_experiment(sc, ExperimentConfig(events=60, seed=5, strategies=("multiclass", "start"),
                                              coverage_restarts=8), cache_dir=tmp_path)
    mc, st = res.results
    assert mc.served == st.served == 60
    assert mc.mean < 0.8 * st.mean and mc.p95 <= st.p95
    assert mc.idle_cost == pytest.approx(13.54, rel=0.01)       # the best-known J of the README
    assert res.best().name == "multiclass" and "lowest mean waiting time" in res.notes[-1]
    text = format_run(res)
    assert "multi-class coverage" in text and "parked at start" in text and "note: " in text


def test_bad_settings_are_user_errors(tmp_path):
    sc = small_scenario()
    for cfg, word in [(ExperimentConfig(events=0), "events"), (ExperimentConfig(events=3, rate=0.0), "rate"),
                      (ExperimentConfig(events=3, service=math.nan), "service"),
                      (ExperimentConfig(events=3, strategies=("best",)), "strategies")]:
        with pytest.raises(UserError, match=word):
            run_experiment(sc, cfg, cache_dir=tmp_path)
    line = Scenario(Arena([5.0], 0.1), [EventClass(m=1, rate=1.0, density="uniform")], FleetSpec(n=1))
    with pytest.raises(UserError, match="2-D or 3-D"):
        run_experiment(line, ExperimentConfig(events=3), cache_dir=tmp_path)


def test_time_stepped_baseline_agrees_with_the_event_driven_simulation(shared_cache):
    sc = small_scenario()
    kw = dict(events=8, seed=2, rate=0.15, service=1.0, strategies=("multiclass", "start"), coverage_restarts=4)
    ev = run_experiment(sc, ExperimentConfig(**kw), cache_dir=shared_cache)
    dt = 0.02
    ts = run_experiment(sc, ExperimentConfig(**kw, dt=dt), cache_dir=shared_cache)
    for a, b in zip(ev.results, ts.results):
        assert a.served == b.served == 8
        # stepping delays submission and each arrival to the next step (and so shifts where
        # the moving UAVs are at dispatch): every wait within a few steps
        np.testing.assert_allclose(b.waiting, a.waiting, atol=4 * dt)
        assert abs(b.mean - a.mean) < 2 * dt and b.queued == a.queued
        assert b.flown == pytest.approx(a.flown, abs=0.2)
