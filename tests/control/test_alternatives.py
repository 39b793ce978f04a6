"""Appendix C setpoint selectors on small hand-made paths."""
import numpy as np
import pytest

from groundstation.control.reference.alternatives import (
    box_arrays,
    error_radius_select,
    lengthened_setpoint,
    line_of_sight_select,
    radius_select,
    segments_hit_boxes,
)
from groundstation.core.arena import Box

W = np.array([[[i * 0.1, 0.0, 1.0] for i in range(10)]])  # 10 waypoints along x, 0.1 m apart
NWP = np.array([10])


def test_radius_picks_farthest_contiguous_inside():
    x = np.array([[0.12, 0.0, 1.0]])
    assert radius_select(x, W, NWP, np.array([0]), 0.25)[0] == 3  # 0.3 is 0.18 away, 0.4 is 0.28
    assert radius_select(np.array([[5.0, 0, 1]]), W, NWP, np.array([2]), 0.25)[0] == 2  # nothing inside
    assert radius_select(np.array([[0.9, 0, 1]]), W, NWP, np.array([7]), 0.25)[0] == 9  # end of path


def test_error_radius_advances_only_when_reached():
    assert error_radius_select(np.array([[0.0, 0.3, 1.0]]), W, NWP, np.array([0]), 0.1)[0] == 0
    assert error_radius_select(np.array([[0.21, 0.0, 1.0]]), W, NWP, np.array([2]), 0.05)[0] == 3
    assert error_radius_select(np.array([[0.9, 0.0, 1.0]]), W, NWP, np.array([9]), 0.05)[0] == 9


def test_segment_box_slab_test():
    lo, hi = box_arrays([Box([0.4, -0.1], [0.5, 0.1])])
    assert lo[0].tolist() == [0.4, -0.1, -np.inf]
    p0 = np.array([[0.0, 0.0, 1.0]])
    p1 = np.array([[[0.3, 0, 1], [0.6, 0, 1], [0.6, 0.5, 1], [0.45, 0.0, 1]]])
    assert segments_hit_boxes(p0, p1, lo, hi)[0].tolist() == [False, True, False, True]


def test_line_of_sight_stops_before_obstacle():
    lo, hi = box_arrays([Box([0.1, 0.15], [0.2, 0.35])])
    # path goes along x then the drone is offset in y so the box hides waypoints past x = 0.3
    x = np.array([[0.0, 0.5, 1.0]])
    Wy = W.copy()
    Wy[0, :, 1] = np.where(W[0, :, 0] > 0.25, 0.0, 0.5)
    j = line_of_sight_select(x, Wy, NWP, np.array([0]), 2.0, lo, hi)[0]
    assert j == 2  # waypoint 3 at (0.3, 0) is hidden behind the box
    reach_only = line_of_sight_select(np.array([[0.0, 0, 1]]), W, NWP, np.array([0]), 0.35, lo[:0], hi[:0])
    assert reach_only[0] == 3  # reach cap


def test_lengthened_setpoint_by_hand():
    x = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    tgt = np.array([[0.1, 0.0, 1.0], [0.1, 0.0, 1.0]])
    sp = lengthened_setpoint(x, tgt, np.array([np.inf, 0.2]), k=3.0, r_sharp=0.1)
    # straight: c = 3 -> 4x the vector; r = 0.2: kappa_n = 0.5 -> c = 1.5 -> 2.5x
    assert sp == pytest.approx(np.array([[0.4, 0, 1], [0.25, 0, 1]]))
