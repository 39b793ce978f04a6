"""Poisson event stream: deterministic for a seed, following the scenario densities."""
import numpy as np
import pytest

from groundstation.core.arena import Arena, Box
from groundstation.coverage.scenario import EventClass
from groundstation.dispatch import poisson_events

ARENA = Arena([6.0, 4.0], 0.05, [Box([2.9, 0.0], [3.1, 2.8])])
CLASSES = [EventClass(m=1, rate=2.0, density="uniform"),
           EventClass(m=2, rate=1.0, density="gaussian", mean=[4.5, 1.0], sigma=[0.5, 0.5])]


def test_deterministic_for_a_seed():
    a = poisson_events(ARENA, CLASSES, 0.5, seed=7, count=50)
    b = poisson_events(ARENA, CLASSES, 0.5, seed=7, count=50)
    c = poisson_events(ARENA, CLASSES, 0.5, seed=8, count=50)
    assert a == b
    assert a != c
    assert [e.id for e in a] == [f"p{i}" for i in range(1, 51)]
    assert all(x.arrival_time < y.arrival_time for x, y in zip(a, a[1:]))


def test_arrivals_are_poisson_and_classes_follow_the_rates():
    ev = poisson_events(ARENA, CLASSES, 2.0, seed=1, horizon=2000.0)
    n = len(ev)
    assert abs(n - 4000) < 4 * np.sqrt(4000)                 # Poisson count, mean rate * horizon
    gaps = np.diff([0.0] + [e.arrival_time for e in ev])
    assert abs(gaps.mean() - 0.5) < 4 * 0.5 / np.sqrt(n)
    assert abs(gaps.std() - 0.5) < 0.05                       # exponential: std = mean
    frac2 = np.mean([e.m == 2 for e in ev])
    assert abs(frac2 - 1 / 3) < 4 * np.sqrt(2 / 9 / n)
    assert max(e.arrival_time for e in ev) < 2000.0


def test_positions_follow_the_densities_and_avoid_obstacles():
    ev = poisson_events(ARENA, CLASSES, 1.0, seed=3, count=6000)
    pos = np.array([e.position for e in ev])
    m = np.array([e.m for e in ev])
    assert not ARENA.in_obstacle(pos).any() and ARENA.inside(pos).all()
    # uniform class: share left of the wall = free area share (x < 2.9 of the free area)
    u = pos[m == 1]
    free_left = 2.9 * 4.0
    free_total = 6.0 * 4.0 - 0.2 * 2.8
    p = free_left / free_total
    assert abs(np.mean(u[:, 0] < 2.9) - p) < 4 * np.sqrt(p * (1 - p) / len(u))
    # quadrant counts of the right part agree with area shares (chi-square, 3 dof)
    r = u[u[:, 0] > 3.1]
    obs = np.histogram2d(r[:, 0], r[:, 1], bins=[[3.1, 4.55, 6.0], [0.0, 2.0, 4.0]])[0].ravel()
    chi2 = ((obs - len(r) / 4) ** 2 / (len(r) / 4)).sum()
    assert chi2 < 16.3                                         # p = 0.001 at 3 dof
    # gaussian class: mean and spread of the gaussian truncated to free space, computed
    # independently on the free cells
    g = pos[m == 2]
    c = ARENA.centres[ARENA.free_mask.ravel()]
    w = np.exp(-0.5 * (((c - [4.5, 1.0]) / 0.5) ** 2).sum(axis=1))
    w /= w.sum()
    mu = w @ c
    sd = np.sqrt(w @ (c - mu) ** 2 + ARENA.resolution ** 2 / 12)
    assert np.all(np.abs(g.mean(axis=0) - mu) < 4 * sd / np.sqrt(len(g)))
    np.testing.assert_allclose(g.std(axis=0), sd, rtol=0.06)
    assert mu[1] > 0.95 and sd[1] < 0.5          # truncated at y = 0: pushed up, narrower


def test_service_times_and_bad_arguments():
    ev = poisson_events(ARENA, CLASSES, 1.0, seed=0, count=3000, service_time=4.0, service="exponential")
    s = np.array([e.service_time for e in ev])
    assert abs(s.mean() - 4.0) < 4 * 4.0 / np.sqrt(3000)
    assert all(e.service_time == 2.0 for e in poisson_events(ARENA, CLASSES, 1.0, seed=0, count=5, service_time=2.0))
    with pytest.raises(ValueError, match="rate"):
        poisson_events(ARENA, CLASSES, 0.0, seed=0, count=5)
    with pytest.raises(ValueError, match="exactly one"):
        poisson_events(ARENA, CLASSES, 1.0, seed=0)
