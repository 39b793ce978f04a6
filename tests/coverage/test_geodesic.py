"""Geodesic distances around obstacles against hand-computed lengths (FORMAT.md d(q, p))."""
import math

import numpy as np
import pytest

from groundstation.core.arena import Arena, Box
from groundstation.coverage.geodesic import Geometry


def geo(size, res, boxes):
    a = Arena(list(size), res, [Box(list(lo), list(hi)) for lo, hi in boxes])
    a.validate()
    return Geometry.from_arena(a)


def dist(g, q, p):
    q = np.atleast_2d(np.asarray(q, float))
    d, u = g.distances(q, g.visibility(q), np.atleast_2d(np.asarray(p, float)))
    return d[:, 0], u[:, 0]


def test_around_the_lab_wall_by_hand():
    g = geo((6.0, 4.0), 0.05, [((2.9, 0.0), (3.1, 2.8))])
    # over the wall's top: (2, 1) -> (2.9, 2.8) -> (3.1, 2.8) -> (4, 1)
    leg = math.hypot(0.9, 1.8)
    d, u = dist(g, [2.0, 1.0], [4.0, 1.0])
    assert d[0] == pytest.approx(2 * leg + 0.2, abs=1e-7)
    # gradient at p: unit vector from the last corner (3.1, 2.8) to p
    assert u[0] == pytest.approx(np.array([0.9, -1.8]) / leg, abs=1e-7)
    # one corner only: (2.5, 0.5) -> (2.9, 2.8) -> (3.5, 3.5), which sees over the wall
    d, _ = dist(g, [2.5, 0.5], [3.5, 3.5])
    assert d[0] == pytest.approx(math.hypot(0.4, 2.3) + math.hypot(0.6, 0.7), abs=1e-7)
    # in sight: straight line
    d, _ = dist(g, [1.0, 3.5], [5.0, 3.0])
    assert d[0] == pytest.approx(math.hypot(4.0, 0.5), abs=1e-12)


def test_touching_boxes_block_jointly_and_grazing_a_face_is_free():
    g = geo((4.0, 4.0), 0.1, [((1.0, 1.0), (2.0, 2.0)), ((2.0, 1.0), (3.0, 2.0))])
    d, _ = dist(g, [2.0, 3.0], [2.0, 0.5])                # through the shared face: blocked
    assert d[0] == pytest.approx(math.hypot(1, 1) + 1 + math.hypot(1, 0.5), abs=1e-7)
    d, _ = dist(g, [0.5, 2.0], [3.5, 2.0])                # along the top faces: free
    assert d[0] == pytest.approx(3.0, abs=1e-7)


def test_two_walls_need_two_detours():
    g = geo((10.0, 6.0), 0.1, [((3.0, 0.0), (3.5, 4.0)), ((6.0, 2.0), (6.5, 6.0))])
    d, _ = dist(g, [1.0, 1.0], [9.0, 5.0])
    expect = math.hypot(2.0, 3.0) + 0.5 + math.hypot(2.5, 2.0) + 0.5 + math.hypot(2.5, 3.0)
    assert d[0] == pytest.approx(expect, abs=1e-6)


def test_3d_over_a_box_exact_off_sample():
    # a 1 m high slab across the whole y range: paths go over its top edges
    g = geo((4.0, 2.0, 2.0), 0.1, [((1.5, 0.0, 0.0), (2.5, 2.0, 1.0))])
    q, p = [0.5, 0.33, 0.5], [3.5, 1.71, 0.3]
    # unfold: horizontal run = 1 + 1 + 1 along x, rises 0.5 and 0.7; y offset 1.38 spread
    # over the unfolded length. Exact: straight line in the unfolded plane.
    unfolded = math.hypot(math.hypot(1.0, 0.5) + 1.0 + math.hypot(1.0, 0.7), 1.71 - 0.33)
    d, _ = dist(g, q, p)
    assert d[0] == pytest.approx(unfolded, rel=1e-6)


def test_3d_around_a_pillar_edge_exact():
    g = geo((3.0, 3.0, 2.0), 0.1, [((1.0, 1.0, 0.0), (2.0, 2.0, 2.0))])   # floor-to-ceiling pillar
    q, p = [0.5, 1.2, 0.2], [1.8, 2.5, 1.7]
    # around the vertical edge x = 1, y = 2: horizontal legs to the edge, unfolded with the rise
    horizontal = math.hypot(0.5, 0.8) + math.hypot(0.8, 0.5)
    d, _ = dist(g, q, p)
    assert d[0] == pytest.approx(math.hypot(horizontal, 1.5), rel=1e-6)


def test_1d_obstacle_cuts_the_segment():
    g = geo((5.0,), 0.1, [((2.0,), (3.0,))])
    d, _ = dist(g, [[1.0], [4.0]], [0.5])
    assert d[0] == pytest.approx(0.5) and np.isinf(d[1])


def test_project_moves_out_of_boxes_and_into_the_arena():
    g = geo((6.0, 4.0), 0.05, [((2.9, 0.0), (3.1, 2.8))])
    P = g.project(np.array([[2.95, 1.0], [3.08, 2.0], [3.0, 2.79], [-1.0, 5.0]]), 1e-4)
    a = Arena([6.0, 4.0], 0.05, [Box([2.9, 0.0], [3.1, 2.8])])
    assert a.is_free(P).all()
    assert P[0, 0] < 2.9 and P[1, 0] > 3.1 and P[2, 1] > 2.8
    assert P[3] == pytest.approx([1e-4, 4.0 - 1e-4])


def test_3d_cost_matches_a_finely_sampled_reference():
    # reference: bends restricted to edge samples every 2 cm (no sliding): converges to the
    # exact geodesic from above as the spacing shrinks; the default (sliding) must agree
    from dataclasses import replace

    from groundstation.coverage.cost import CoverageProblem, cost
    from groundstation.coverage.scenario import EventClass

    arena = Arena([2.0, 2.0, 1.0], 0.1, [Box([0.8, 0.0, 0.0], [1.2, 1.4, 0.7]),
                                         Box([0.2, 1.5, 0.3], [0.6, 1.9, 1.0])])
    arena.validate()
    ev = [EventClass(1, 1.0, "uniform"), EventClass(2, 1.0, "uniform")]
    P = np.array([[0.4, 0.5, 0.5], [1.6, 0.6, 0.3], [1.0, 1.7, 0.6]])
    default = CoverageProblem.from_arena(arena, ev)
    fine = CoverageProblem.from_arena(arena, ev, node_spacing=0.02)
    geo = replace(fine.geometry, elo=fine.geometry.nodes.copy(), ehi=fine.geometry.nodes.copy())
    ref = replace(fine, geometry=geo)
    J, Jref = cost(default, P, np.ones(3)), cost(ref, P, np.ones(3))
    assert J <= Jref * (1 + 1e-9)
    assert J == pytest.approx(Jref, rel=5e-4)
