"""Optimisers find the known optima; fast <= Algorithm 3 on the shipped scenarios."""
import numpy as np
import pytest

from groundstation.coverage import CoverageProblem, cost, gradient, load_scenario, optimise
from groundstation.coverage.algorithm3 import GridGraph, tessellation_computation
from groundstation.coverage.optimise import lloyd
from tests.coverage.helpers import SCENARIOS, problem, uniform

BEST = {"square-3-uavs-pairs": 13.540, "lab-with-wall": 1.8624}


@pytest.fixture(scope="module")
def shipped():
    out = {}
    for name in BEST:
        sc = load_scenario(SCENARIOS / f"{name}.toml")
        out[name] = (sc, CoverageProblem.from_scenario(sc))
    return out


def test_one_uav_goes_to_the_centre():
    pr = problem((6.0, 4.0), 0.1, [uniform()])
    r = optimise(pr, np.ones(1), start=[[0.5, 3.5]], restarts=1)
    assert r.positions[0] == pytest.approx([3.0, 2.0], abs=1e-3)
    assert r.cost == pytest.approx((36 + 16 - 0.02) / 12, rel=1e-6)


def test_two_uavs_equal_m1_m2_rates_meet_at_the_centroid():
    # Fig. 3: J = (I(p1) + I(p2)) / 2, optimum with both UAVs coincident at the centroid
    pr = problem((10.0, 10.0), 0.1, [uniform(1), uniform(2)])
    r = optimise(pr, np.ones(2), start=[[1.0, 1.0], [9.0, 2.0]], restarts=4)
    assert r.positions == pytest.approx(np.array([[5.0, 5.0], [5.0, 5.0]]), abs=1e-3)
    assert r.cost == pytest.approx((200 - 0.02) / 12, rel=1e-6)


def test_segment_two_uavs_at_quarters():
    L = 6.0
    pr = problem((L,), 0.01, [uniform()])
    r = optimise(pr, np.ones(2), restarts=4, seed=2)
    assert np.sort(r.positions[:, 0]) == pytest.approx([L / 4, 3 * L / 4], abs=2e-3)
    assert r.cost == pytest.approx(L * L / 48, rel=1e-3)


@pytest.mark.parametrize("name", list(BEST))
def test_shipped_scenarios_reach_best_known_and_beat_algorithm3(shipped, name):
    sc, pr = shipped[name]
    speeds = sc.fleet.speeds
    fast = optimise(pr, speeds, start=sc.fleet.start, method="fast", seed=0)
    assert fast.cost <= BEST[name] * 1.005
    assert fast.cost == pytest.approx(cost(pr, fast.positions, speeds), rel=1e-12)
    assert sc.arena.is_free(fast.positions).all()
    assert np.abs(gradient(pr, fast.positions, speeds)).max() < 2e-2 * fast.cost
    alg3 = optimise(pr, speeds, start=sc.fleet.start, method="algorithm3", seed=0)
    assert sc.arena.is_free(alg3.positions).all()
    assert alg3.cost < cost(pr, alg3.history[0], speeds)          # it did descend
    assert fast.cost <= alg3.cost
    print(f"{name}: fast J = {fast.cost:.5f} in {fast.seconds:.2f} s, "
          f"Algorithm 3 J = {alg3.cost:.5f} in {alg3.seconds:.2f} s ({alg3.iterations} steps)")


def test_lab_optimum_has_one_fast_uav_alone_left_of_the_wall(shipped):
    sc, pr = shipped["lab-with-wall"]
    r = optimise(pr, sc.fleet.speeds, start=sc.fleet.start, seed=0)
    left = r.positions[:, 0] < 2.9
    assert left.sum() == 1 and sc.fleet.speeds[left][0] == 1.0


def test_fast_path_descends_monotonically():
    pr = problem((6.0, 4.0), 0.05, [uniform(1, 2.0), uniform(2)], boxes=[((2.9, 0.0), (3.1, 2.8))])
    speeds = np.array([1.0, 0.5, 0.8])
    P, ev, path, evals = lloyd(pr, speeds, np.array([[0.3, 0.3], [0.6, 0.3], [5.5, 3.5]]))
    costs = [cost(pr, p, speeds) for p in path]
    assert np.all(np.diff(costs) < 0) and len(costs) > 3
    assert costs[-1] == pytest.approx(ev.cost)


def test_algorithm2_control_integral_points_down_the_gradient():
    pr = problem((6.0, 4.0), 0.1, [uniform()])
    graph = GridGraph(pr)
    v = graph.vertex_of(np.array([[1.05, 0.95]]))
    g, z = tessellation_computation(graph, v)
    I = (g[0][:, None] * z[0] * pr.weights[0][:, None]).sum(axis=0)
    grad = gradient(pr, pr.points[v], np.ones(1))[0]
    cos = -I @ grad / np.linalg.norm(I) / np.linalg.norm(grad)
    assert cos > 0.99
    # graph distances are 8-neighbour paths: never shorter than straight lines
    straight = np.linalg.norm(pr.points - pr.points[v[0]], axis=1)
    assert np.all(g[0] >= straight - 1e-9) and np.median(g[0] / np.maximum(straight, 1e-9)) > 1.01


def test_algorithm3_single_uav_reaches_the_centre_cell():
    pr = problem((4.0, 4.0), 0.1, [uniform()])
    r = optimise(pr, np.ones(1), start=[[0.3, 3.7]], method="algorithm3")
    assert r.positions[0] == pytest.approx([2.0, 2.0], abs=0.11)
    assert r.iterations >= 17          # one neighbour step per iteration: >= 17 diagonal steps


def test_bad_method():
    pr = problem((2.0,), 0.1, [uniform()])
    with pytest.raises(ValueError, match="method"):
        optimise(pr, np.ones(1), method="newton")
