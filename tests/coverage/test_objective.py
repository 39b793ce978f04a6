"""Objective "mean" (eq. 1 with f(x) = x, the k-median form): cost against brute force and
closed forms, gradient against finite differences, the optimiser against independent
optima (weighted median, Fermat point), and the squared default left exactly as it was."""
import dataclasses
import json

import numpy as np
import pytest
from scipy.optimize import minimize

from groundstation.app.cli import main
from groundstation.coverage import CoverageProblem, CoverageTable, cost, evaluate, gradient, load_scenario, optimise
from tests.coverage.helpers import SCENARIOS, gaussian, problem, uniform

WALL = ((1.9, 0.0), (2.1, 1.8))
# J of today's fast optimiser (defaults, seed 0, the scenario's start) before the objective existed
SQUARED_BEFORE = {"square-3-uavs-pairs": 13.540000000000047, "lab-with-wall": 1.862420382706829}


def brute(pr, P, speeds, f):
    """sum_m sum_j W_m[j] mmin_m f(d / s), from the geometry's exact distance matrix."""
    d, _ = pr.geometry.distances(pr.points, pr.vis, np.asarray(P, float))
    t = np.sort(f(d / np.asarray(speeds)[None, :]), axis=1)
    return sum(float(W @ t[:, min(m, len(P)) - 1]) for m, W in zip(pr.levels, pr.weights))


def test_mean_cost_is_the_expected_m_th_travel_time_around_a_wall():
    sq = problem((4.0, 3.0), 0.1, [uniform(1, 2.0), gaussian((3.0, 1.0), (0.4, 0.4), m=2)], boxes=[WALL])
    mn = sq.with_objective("mean")
    P, s = np.array([[0.7, 0.6], [3.2, 2.5], [3.4, 0.4]]), np.array([1.0, 0.6, 1.3])
    assert cost(mn, P, s) == pytest.approx(brute(mn, P, s, lambda x: x), rel=1e-12)
    assert cost(sq, P, s) == pytest.approx(brute(sq, P, s, np.square), rel=1e-12)
    assert mn.objective == "mean" and sq.objective == "squared" and mn.points is sq.points


def test_mean_cost_closed_form_on_a_segment_and_speed_scaling():
    L = 6.0
    pr = problem((L,), 0.01, [uniform()]).with_objective("mean")
    for x in (3.0, 1.0, 0.2):
        assert cost(pr, np.array([[x]]), np.ones(1)) == pytest.approx((x * x + (L - x) ** 2) / (2 * L), rel=1e-4)
    P = np.array([[1.5]])
    assert cost(pr, P, np.array([0.5])) == pytest.approx(2 * cost(pr, P, np.ones(1)), rel=1e-12)


def test_mean_gradient_matches_finite_differences_around_a_wall():
    pr = problem((4.0, 3.0), 0.05, [uniform(1), uniform(2, 0.5)], boxes=[WALL]).with_objective("mean")
    P, s = np.array([[0.83, 0.61], [3.17, 2.43], [2.71, 0.52]]), np.array([1.0, 0.7, 1.2])
    g = gradient(pr, P, s)
    h = 1e-5
    num = np.zeros_like(P)
    for i in range(len(P)):
        for a in range(2):
            Pp, Pm = P.copy(), P.copy()
            Pp[i, a] += h
            Pm[i, a] -= h
            num[i, a] = (cost(pr, Pp, s) - cost(pr, Pm, s)) / (2 * h)
    np.testing.assert_allclose(g, num, rtol=2e-3, atol=1e-6)


def test_weiszfeld_target_is_the_geometric_median_step():
    """p - grad / mass is the weighted mean of the cells with weights W / |p - q| (eq. 1, f = x)."""
    pr = problem((3.0, 2.0), 0.1, [uniform()]).with_objective("mean")
    P = np.array([[0.70, 1.40]])      # a cell corner: every cell centre is over half a cell away
    ev = evaluate(pr, P, np.ones(1))
    w = pr.weights[0] / np.maximum(np.linalg.norm(pr.points - P[0], axis=1), 0.05)
    np.testing.assert_allclose(ev.target[0], (w[:, None] * pr.points).sum(0) / w.sum(), rtol=1e-10)


def test_one_uav_goes_to_the_weighted_median_not_the_mean():
    pr = problem((10.0,), 0.05, [uniform(rate=1.0), gaussian((8.5,), (0.3,), rate=1.0)])
    q, w = pr.points[:, 0], pr.weights.sum(0)
    median = q[np.searchsorted(np.cumsum(w), 0.5)]
    centroid = float(w @ q)
    r_sq = optimise(pr, np.ones(1), restarts=3)
    r_mn = optimise(pr.with_objective("mean"), np.ones(1), restarts=3)
    assert r_sq.positions[0, 0] == pytest.approx(centroid, abs=0.01)
    assert r_mn.positions[0, 0] == pytest.approx(median, abs=0.05)
    assert abs(median - centroid) > 0.5              # the two objectives really differ here


def test_one_uav_goes_to_the_fermat_point_of_three_hot_spots():
    spots = np.array([[1.0, 1.0], [7.0, 1.5], [3.0, 5.0]])
    pr = problem((8.0, 6.0), 0.05, [gaussian(c, (0.08, 0.08)) for c in spots]).with_objective("mean")
    fermat = minimize(lambda p: np.linalg.norm(spots - p, axis=1).sum(), spots.mean(0), tol=1e-12).x
    r = optimise(pr, np.ones(1), restarts=4)
    assert np.linalg.norm(r.positions[0] - fermat) < 0.05
    assert np.linalg.norm(spots.mean(0) - fermat) > 0.5


@pytest.fixture(scope="module")
def lab():
    sc = load_scenario(SCENARIOS / "lab-with-wall.toml")
    return sc, CoverageProblem.from_scenario(sc)


def test_each_objective_is_lowest_at_its_own_optimum_on_the_lab(lab):
    sc, sq = lab
    mn = sq.with_objective("mean")
    s = sc.fleet.speeds
    p_sq = optimise(sq, s, start=sc.fleet.start, restarts=8).positions
    p_mn = optimise(mn, s, start=sc.fleet.start, restarts=8).positions
    assert cost(mn, p_mn, s) < cost(mn, p_sq, s) * (1 - 1e-3)
    assert cost(sq, p_sq, s) < cost(sq, p_mn, s)
    assert np.abs(np.sort(p_mn, axis=0) - np.sort(p_sq, axis=0)).max() > 0.05


@pytest.mark.parametrize("name", list(SQUARED_BEFORE))
def test_the_squared_default_is_exactly_what_it_was(name):
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    assert sc.objective == "squared"
    r = optimise(CoverageProblem.from_scenario(sc), sc.fleet.speeds, start=sc.fleet.start)
    assert r.cost == pytest.approx(SQUARED_BEFORE[name], rel=1e-12, abs=0)


def test_scenario_key_cli_and_table(tmp_path, capsys):
    text = (SCENARIOS / "lab-with-wall.toml").read_text()
    p = tmp_path / "mean.toml"
    p.write_text('objective = "mean"\n' + text)
    sc = load_scenario(p)
    assert sc.objective == "mean"
    assert main(["coverage", str(p), "--json", "--restarts", "2"]) == 0
    obj = json.loads(capsys.readouterr().out)
    pr = CoverageProblem.from_scenario(sc)
    assert pr.objective == "mean"
    assert obj["cost"] == pytest.approx(cost(pr, np.asarray(obj["positions"]), sc.fleet.speeds), rel=1e-12)
    squared = dataclasses.replace(sc, objective="squared")
    assert "objective" not in squared.content() and sc.content()["objective"] == "mean"
    t_mean = CoverageTable(sc, restarts=2, cache_dir=tmp_path, progress=False, precompute=False)
    t_sq = CoverageTable(squared, restarts=2, cache_dir=tmp_path, progress=False, precompute=False)
    assert t_mean.key != t_sq.key and t_mean.problem.objective == "mean"
    one = t_mean.positions_for([1.0])
    assert t_mean.cost_for([1.0]) == pytest.approx(cost(t_mean.problem.for_fleet_size(1), one, np.ones(1)), rel=1e-12)
    assert t_mean.cost_for([1.0]) < cost(t_mean.problem.for_fleet_size(1), t_sq.positions_for([1.0]), np.ones(1))
    p.write_text('objective = "median"\n' + text)
    assert main(["coverage", str(p), "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "objective" in err[0] and str(p) in err[0]
