"""Slots of an event needing several UAVs: the event waits for its last UAV, so the slots
and their assignment are chosen for the earliest last arrival (a slow UAV gets the near
slot), exactly (the bottleneck assignment against brute force)."""
from itertools import permutations

import numpy as np

from groundstation.core.arena import Arena
from groundstation.dispatch import SeparationConfig
from groundstation.dispatch.geometry import bottleneck_assignment
from groundstation.dispatch.slots import event_slots
from groundstation.planning import PlannerConfig, PlanningGrid, plan


def test_bottleneck_assignment_is_the_min_max_then_min_sum():
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(1, 6))
        T = np.round(rng.random((n, n)), 2)         # ties on purpose
        r, c = bottleneck_assignment(T)
        assert sorted(r.tolist()) == list(range(n)) and sorted(c.tolist()) == list(range(n))
        best = min((max(T[i, p[i]] for i in range(n)), sum(T[i, p[i]] for i in range(n))) for p in permutations(range(n)))
        assert T[r, c].max() == best[0] and abs(T[r, c].sum() - best[1]) < 1e-12


def test_the_slow_uav_gets_the_near_slot():
    """A fast UAV straight left of the event, a slow one up-left: the speed-blind choice
    (shortest total distance) gives the slow UAV a slot on the far side of the circle's
    best rotation for the pair; the speed-aware one lets the slow UAV, which decides the
    wait, arrive first."""
    grid = PlanningGrid(Arena(size=np.array([6.0, 4.0]), resolution=0.05), PlannerConfig(altitude=1.0))
    goal = np.array([3.0, 2.0, 1.0])
    pos = np.array([[1.0, 2.0, 1.0], [2.2, 2.8, 1.0]])
    speeds = np.array([1.0, 0.25])
    paths = [plan(grid, p, goal, snap=0.3) for p in pos]
    etas = np.array([p.length for p in paths]) / speeds
    sep = SeparationConfig(distance=0.35)

    def last(slots):
        return max(np.linalg.norm(s[:2] - p[:2]) / v for s, p, v in zip(slots, pos, speeds))

    blind = event_slots(grid, sep, goal, paths, pos)
    aware = event_slots(grid, sep, goal, paths, pos, speeds=speeds, etas=etas)
    for slots in (blind, aware):
        assert abs(np.linalg.norm(slots[0][:2] - slots[1][:2]) - 0.35) < 1e-9
    assert last(aware) < last(blind) - 0.05
    # the slow UAV's slot is the one nearest it among the circle's points it could get
    assert np.linalg.norm(aware[1][:2] - pos[1, :2]) < np.linalg.norm(aware[0][:2] - pos[1, :2])
