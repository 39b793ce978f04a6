"""J against closed forms; gradient against finite differences (eq. 1, 4-5, 18-20)."""
import numpy as np
import pytest

from groundstation.coverage.cost import cost, evaluate, gradient
from tests.coverage.helpers import gaussian, problem, uniform


def test_one_uav_at_box_centre_is_the_second_moment():
    a, b, h = 10.0, 6.0, 0.1
    pr = problem((a, b), h, [uniform()])
    J = cost(pr, np.array([[a / 2, b / 2]]), np.ones(1))
    # midpoint rule on cell centres: exact for the discrete sum, (a^2 + b^2 - 2 h^2) / 12
    assert J == pytest.approx((a * a + b * b - 2 * h * h) / 12, rel=1e-12)
    assert J == pytest.approx((a * a + b * b) / 12, rel=1e-3)      # continuous second moment


def test_speed_scales_cost_by_inverse_square():
    pr = problem((4.0, 4.0), 0.1, [uniform()])
    P = np.array([[1.0, 3.0]])
    assert cost(pr, P, np.array([0.5])) == pytest.approx(4 * cost(pr, P, np.ones(1)), rel=1e-12)


def test_segment_1d_closed_forms():
    L = 6.0
    pr = problem((L,), 0.01, [uniform()])
    for x in (3.0, 1.0, 0.2):
        J = cost(pr, np.array([[x]]), np.ones(1))
        assert J == pytest.approx(L * L / 12 + (x - L / 2) ** 2, rel=1e-4)
    # two UAVs, m = 1: optimum at L/4, 3L/4 with J = L^2 / 48; m = 2: max of the two
    J2 = cost(pr, np.array([[L / 4], [3 * L / 4]]), np.ones(2))
    assert J2 == pytest.approx(L * L / 48, rel=1e-4)
    pr2 = problem((L,), 0.01, [uniform(m=2)])
    q = pr2.points[:, 0]
    expect = np.mean(np.maximum((q - 1.0) ** 2, (q - 4.0) ** 2))
    assert cost(pr2, np.array([[1.0], [4.0]]), np.ones(2)) == pytest.approx(expect, rel=1e-12)


def test_two_uavs_equal_m1_m2_rates_is_sum_of_second_moments():
    # min + max = sum: J = (1/2)(I(p1) + I(p2)), minimal with both at the centroid (Fig. 3)
    pr = problem((10.0, 10.0), 0.1, [uniform(1), uniform(2)])
    P = np.array([[3.0, 4.0], [6.5, 8.0]])
    c = np.array([5.0, 5.0])
    I = lambda p: (100 + 100 - 0.02) / 12 + np.sum((p - c) ** 2)
    assert cost(pr, P, np.ones(2)) == pytest.approx(0.5 * (I(P[0]) + I(P[1])), rel=1e-9)
    assert cost(pr, np.array([c, c]), np.ones(2)) == pytest.approx(I(c), rel=1e-9)


def test_gaussian_second_moment_and_mixture_weights():
    sx, sy = 0.4, 0.7
    pr = problem((8.0, 8.0), 0.05, [gaussian((4.0, 4.0), (sx, sy))])
    assert pr.weights.sum() == pytest.approx(1.0)
    J = cost(pr, np.array([[4.0, 4.0]]), np.ones(1))
    assert J == pytest.approx(sx ** 2 + sy ** 2, rel=2e-3)
    # mixture: rates 3 : 1 between uniform and gaussian with the same m
    mix = problem((8.0, 8.0), 0.05, [uniform(rate=3.0), gaussian((4.0, 4.0), (sx, sy))])
    uni = (64 + 64 - 2 * 0.05 ** 2) / 12
    assert cost(mix, np.array([[4.0, 4.0]]), np.ones(1)) == pytest.approx(0.75 * uni + 0.25 * J, rel=1e-9)


def test_gaussian_truncated_to_free_space():
    pr = problem((4.0, 4.0), 0.1, [gaussian((2.0, 2.0), (1.0, 1.0))], boxes=[((1.0, 1.0), (2.5, 2.5))])
    assert pr.weights.sum() == pytest.approx(1.0)
    assert len(pr.points) == 16 * 10 * 10 - 15 * 15


def test_geodesic_cost_behind_wall_exceeds_euclidean():
    walled = problem((6.0, 4.0), 0.05, [uniform()], boxes=[((2.9, 0.0), (3.1, 2.8))])
    P = np.array([[1.0, 1.0]])
    q = walled.points
    euclid = np.sum((q - P) ** 2, axis=1) @ walled.weights[0]
    J = cost(walled, P, np.ones(1))
    assert J > 1.15 * euclid


@pytest.mark.parametrize("case", ["free2d", "wall2d", "box3d"])
def test_gradient_matches_finite_differences(case):
    rng = np.random.default_rng(3)
    if case == "free2d":
        pr = problem((5.0, 4.0), 0.05, [uniform(1, 2.0), gaussian((3.5, 1.0), (0.6, 0.5), m=2)])
        P = np.array([[1.0, 1.2], [3.3, 2.9], [4.1, 0.7]])
    elif case == "wall2d":
        pr = problem((6.0, 4.0), 0.05, [uniform(1, 2.0), gaussian((4.5, 1.0), (0.5, 0.5), m=2)],
                     boxes=[((2.9, 0.0), (3.1, 2.8))])
        P = np.array([[1.2, 1.4], [4.3, 1.9], [3.9, 0.8], [5.0, 1.3]])
    else:
        pr = problem((2.0, 2.0, 1.0), 0.1, [uniform(1), uniform(2, 0.5)], boxes=[((0.8, 0.0, 0.0), (1.2, 1.4, 0.7))])
        P = np.array([[0.4, 0.5, 0.5], [1.6, 0.6, 0.3], [1.0, 1.7, 0.6]])
    speeds = 0.5 + rng.random(len(P))
    g = gradient(pr, P, speeds)
    fd = np.zeros_like(P)
    h = 1e-5
    for i in range(P.shape[0]):
        for a in range(P.shape[1]):
            e = np.zeros_like(P)
            e[i, a] = h
            fd[i, a] = (cost(pr, P + e, speeds) - cost(pr, P - e, speeds)) / (2 * h)
    assert np.linalg.norm(g - fd) <= 2e-3 * np.linalg.norm(fd)
    assert np.abs(g - fd).max() <= 5e-3 * np.abs(fd).max()


def test_lloyd_target_is_the_centroid_without_obstacles():
    pr = problem((4.0, 2.0), 0.1, [uniform()])
    ev = evaluate(pr, np.array([[0.5, 0.5]]), np.array([0.7]))
    assert ev.target[0] == pytest.approx([2.0, 1.0], abs=1e-9)
    assert ev.mass[0] == pytest.approx(1 / 0.49)
