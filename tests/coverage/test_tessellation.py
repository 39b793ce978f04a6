"""m-th closest tessellations Z_i^m on the report's Fig. 2 example (n = 3, m = 2)."""
import numpy as np

from groundstation.coverage.cost import ranks
from groundstation.coverage.tessellation import ranks_from_times, recursive_tessellation
from tests.coverage.helpers import problem, uniform

P3 = np.array([[2.0, 2.0], [8.0, 3.0], [4.0, 8.0]])


def test_fig2_example_by_hand():
    pr = problem((10.0, 10.0), 0.5, [uniform(1), uniform(2)])
    rk = ranks(pr, P3, np.ones(3))
    assert rk.shape == (len(pr.points), 2)
    at = lambda x, y: rk[np.argmin(np.sum((pr.points - [x, y]) ** 2, axis=1))]
    assert list(at(0.25, 0.25)) == [0, 1]      # near UAV 0; (8,3) closer than (4,8)
    assert list(at(9.75, 0.25)) == [1, 0]
    assert list(at(9.75, 9.75)) == [2, 1]      # |(9.75,9.75)-(4,8)| < |.-(8,3)|
    assert list(at(0.25, 9.75)) == [2, 0]
    assert list(at(6.25, 5.25)) == [1, 2]      # 8.1 < 12.6 < 28.6 (squared distances)
    assert list(at(5.25, 4.25)) == [1, 0]      # exact tie 0 vs 2 (15.625): lower index first


def test_fig2_construction_equals_rank_order():
    # Section III-A: Voronoi Z^1, leave out i, X_k^i, T_k^{2,i} = Z_i^1 cap X_k^i, Z_k^2 = U_i T
    pr = problem((10.0, 10.0), 0.25, [uniform(1), uniform(2)])
    T = np.sum((pr.points[:, None, :] - P3[None]) ** 2, axis=2)
    Z1 = np.argmin(T, axis=1)
    Z2 = np.empty_like(Z1)
    for i in range(3):
        cells = Z1 == i
        others = [k for k in range(3) if k != i]
        Z2[cells] = np.array(others)[np.argmin(T[cells][:, others], axis=1)]
    assert np.array_equal(ranks(pr, P3, np.ones(3))[:, 0], Z1)
    assert np.array_equal(ranks(pr, P3, np.ones(3))[:, 1], Z2)
    assert np.array_equal(recursive_tessellation(T, 2), np.stack([Z1, Z2], 1))
    # every UAV's Z^2 is non-empty and the Z^2 regions tile the domain
    assert set(np.unique(Z2)) == {0, 1, 2}


def test_recursive_construction_matches_sort_for_higher_m():
    rng = np.random.default_rng(1)
    T = rng.random((500, 6))
    T[:50, 2] = T[:50, 4]                       # ties: lower index first in both
    for M in (1, 2, 3, 5):
        assert np.array_equal(recursive_tessellation(T, M), ranks_from_times(T, M))


def test_speeds_weight_the_regions_and_walls_bend_them():
    pr = problem((10.0, 4.0), 0.1, [uniform(1)])
    P = np.array([[2.5, 2.0], [7.5, 2.0]])
    fast = ranks(pr, P, np.array([2.0, 1.0]))[:, 0]
    assert np.mean(fast == 0) > 0.6                # the faster UAV takes more than half
    walled = problem((10.0, 4.0), 0.1, [uniform(1)], boxes=[((4.0, 0.0), (4.2, 3.6))])
    P = np.array([[3.0, 1.0], [9.0, 1.0]])
    z = ranks(walled, P, np.ones(2))[:, 0]
    behind = (walled.points[:, 0] > 4.2) & (walled.points[:, 0] < 5.0) & (walled.points[:, 1] < 1.0)
    assert np.all(z[behind] == 1)                  # Euclid-closer to UAV 0, but the wall is in the way
    assert np.all(np.hypot(*(walled.points[behind] - P[0]).T) < np.hypot(*(walled.points[behind] - P[1]).T))
