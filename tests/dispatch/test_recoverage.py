"""Re-coverage: Hungarian assignment optimal vs brute force; coincident points separated."""
from itertools import permutations

import numpy as np
import pytest

from groundstation.core.arena import Arena, Box
from groundstation.dispatch import SeparationConfig, polylines_cross, recover
from groundstation.planning import PlanningGrid, path_clear, shortest_cells

ARENA = Arena([10.0, 10.0], 0.1, [Box([3.0, 2.0], [3.6, 9.0]), Box([6.0, 0.0], [6.5, 6.0])])


def independent_length(grid, a, b):
    """A* length between the cells of a and b plus the offset of a from its cell centre."""
    ca = grid.locate(a, "a", grid.inflation + grid.res)
    cb = grid.locate(b, "b", grid.inflation + grid.res)
    L, _ = shortest_cells(grid, ca, cb)
    return L + np.linalg.norm(np.asarray(a)[:2] - grid.centres_of_flat(ca))


@pytest.mark.parametrize("seed", range(5))
def test_assignment_is_optimal_against_brute_force(seed):
    rng = np.random.default_rng(seed)
    grid = PlanningGrid(ARENA)
    free = ARENA.centres[grid.free.ravel()]
    n = int(rng.integers(3, 7))
    pos = free[rng.choice(len(free), n, replace=False)] + rng.uniform(-0.04, 0.04, (n, 2))
    targets = free[rng.choice(len(free), 1)]
    while len(targets) < n:      # coverage points are well apart (coincident ones: other test)
        c = free[rng.choice(len(free), 1)]
        if np.linalg.norm(targets - c, axis=1).min() > 0.5:
            targets = np.vstack([targets, c])
    rc = recover(grid, np.arange(n), pos, np.ones(n), lambda s: targets)
    C = np.array([[independent_length(grid, p, t) for t in targets] for p in pos])
    best = min(sum(C[i, perm[i]] for i in range(n)) for perm in permutations(range(n)))
    assert rc.total_length == pytest.approx(best, abs=1e-6)
    assert rc.separated == 0 and rc.added_length == 0.0
    # every target used once, each path clear and ending on its target
    used = [int(np.argmin(np.linalg.norm(targets - e[:2], axis=1))) for e in rc.targets]
    assert sorted(used) == list(range(n))
    for p, e in zip(rc.paths, rc.targets):
        assert path_clear(grid, p.waypoints)
        np.testing.assert_allclose(p.waypoints[-1], e)


def test_speeds_restrict_which_positions_a_uav_may_take():
    grid = PlanningGrid(Arena([10.0, 10.0], 0.1))
    speeds = np.array([1.0, 0.5, 1.0])
    pos = np.array([[1.0, 1.0], [9.0, 9.0], [1.5, 1.0]])

    def table(s):   # the slow UAV's point is near UAV 0, the fast ones' far away
        return np.array([[8.0, 8.0] if v == 1.0 else [1.2, 1.5] for v in s])
    rc = recover(grid, np.arange(3), pos, speeds, table)
    np.testing.assert_allclose(rc.targets[1, :2], [1.2, 1.5])
    np.testing.assert_allclose(rc.targets[[0, 2], :2], [[8.0, 8.0], [8.0, 8.0]], atol=0.6)


@pytest.mark.parametrize("order", [0, 1])
def test_tied_assignments_prefer_non_crossing(order):
    grid = PlanningGrid(Arena([10.0, 10.0], 0.1))
    pos = np.array([[1.05, 1.05], [2.05, 1.05]])
    tg = np.array([[7.05, 4.05], [8.05, 4.05]])[[order, 1 - order]]
    rc = recover(grid, np.arange(2), pos, np.ones(2), lambda s: tg)
    # octile lengths tie exactly: 2 * (6 + 3 (sqrt2 - 1)) either way; the crossing one is rejected
    assert rc.total_length == pytest.approx(2 * (6 + 3 * (np.sqrt(2) - 1)), abs=1e-6)
    np.testing.assert_allclose(rc.targets[:, :2], [[7.05, 4.05], [8.05, 4.05]])
    assert not polylines_cross(rc.paths[0].waypoints, rc.paths[1].waypoints)


def test_coincident_positions_are_split_and_the_cost_reported():
    grid = PlanningGrid(Arena([10.0, 10.0], 0.1))
    pos = np.array([[1.0, 5.0], [9.0, 5.0], [5.0, 1.0]])
    same = np.array([[5.0, 5.0], [5.0, 5.0], [5.0, 8.0]])      # Fig. 3: two UAVs on one point
    sep = SeparationConfig(mode="split", distance=0.4)
    rc = recover(grid, np.arange(3), pos, np.ones(3), lambda s: same, sep)
    assert rc.separated == 2
    d = np.linalg.norm(rc.targets[:, None, :] - rc.targets[None, :, :], axis=2)
    assert d[np.triu_indices(3, 1)].min() >= 0.4 - 1e-6
    assert np.sum(np.linalg.norm(rc.targets[:, :2] - [5.0, 5.0], axis=1) <= 0.2 + 1e-6) == 2
    assert np.sum(np.linalg.norm(rc.targets[:, :2] - [5.0, 8.0], axis=1) <= 0.15) == 1
    # moving two points by 0.2 m each changes the total path length by at most 0.4 m
    assert -0.4 - 1e-6 <= rc.added_length <= 0.4 + 1e-6


def test_coincident_positions_can_be_stacked_in_height():
    grid = PlanningGrid(Arena([10.0, 10.0], 0.1))
    pos = np.array([[1.0, 5.0, 1.0], [9.0, 5.0, 1.0]])
    sep = SeparationConfig(mode="stack", vertical=0.5, floor=0.3, ceiling=2.0)
    rc = recover(grid, np.arange(2), pos, np.ones(2), lambda s: np.array([[5.0, 5.0], [5.0, 5.0]]), sep)
    np.testing.assert_allclose(rc.targets[:, :2], [[5.0, 5.0], [5.0, 5.0]])
    assert abs(rc.targets[0, 2] - rc.targets[1, 2]) == pytest.approx(0.5)
    L = 4.0 + 0.05 * np.sqrt(2)      # grid length + the UAVs' offset from their cell centres
    assert rc.added_length == pytest.approx(2 * (np.hypot(L, 0.25) - L), abs=1e-6)


def test_cost_fn_prices_the_separation():
    grid = PlanningGrid(Arena([10.0, 10.0], 0.1))
    pos = np.array([[1.0, 1.0], [9.0, 9.0]])
    centre = np.array([[5.0, 5.0], [5.0, 5.0]])

    def spread_cost(p):          # a stand-in coverage cost: squared distance from the centre
        return float(np.sum((np.asarray(p)[:, :2] - 5.0) ** 2))
    rc = recover(grid, np.arange(2), pos, np.ones(2), lambda s: centre, SeparationConfig(distance=0.4),
                 cost_fn=spread_cost)
    assert rc.added_cost == pytest.approx(2 * 0.2 ** 2, abs=1e-9)
    assert recover(grid, np.arange(2), pos, np.ones(2), lambda s: centre).added_cost is None
