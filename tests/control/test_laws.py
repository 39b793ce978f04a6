"""Hand-computed checks of each control law: eq. 14, eq. 15, Appendix D, eq. 16, small-angle map."""
import math

import numpy as np
import pytest

from groundstation.control.attitude import accel_to_attitude, body_to_world, rot2, world_to_body, wrap_angle
from groundstation.control.config import G, ProfileConfig, fig9_profile
from groundstation.control.pathfollow import advance_segments, cross_track, follow, pack_paths
from groundstation.control.profile import circumcircle_2d, circumradius, desired_speed, f_of_r, segment_speeds, waypoint_radii


# ---- eq. 14 -------------------------------------------------------------------------------
def test_eq14_rotation_by_hand():
    v = np.array([[1.0, 0.0], [0.0, 2.0], [3.0, 4.0]])
    out = rot2(v, np.array([np.pi / 2, np.pi, np.pi / 6]))
    c, s = math.cos(np.pi / 6), math.sin(np.pi / 6)
    assert out == pytest.approx(np.array([[0.0, 1.0], [0.0, -2.0], [3 * c - 4 * s, 3 * s + 4 * c]]), abs=1e-12)


def test_world_to_body_yaw_90():
    # yaw 90 deg: body x points along world +y, so world +x is body -y
    assert world_to_body(np.array([[1.0, 0.0]]), np.array([np.pi / 2])) == pytest.approx(np.array([[0.0, -1.0]]))
    assert world_to_body(np.array([[0.0, 1.0]]), np.array([np.pi / 2])) == pytest.approx(np.array([[1.0, 0.0]]))
    v = np.random.default_rng(1).normal(size=(5, 2))
    yaw = np.random.default_rng(2).uniform(-3, 3, 5)
    assert body_to_world(world_to_body(v, yaw), yaw) == pytest.approx(v)


def test_small_angle_mapping_signs_and_values():
    m = np.full(4, 0.032)
    a = np.array([[G * math.tan(0.1), 0, 0], [0, G * math.tan(0.1), 0], [0, G * math.tan(0.1), 0], [0, 0, 1.0]])
    yaw = np.array([0.0, 0.0, np.pi / 2, 0.0])
    roll, pitch, thrust, tsat, thsat = accel_to_attitude(a, yaw, m, 0.35, 0.55)
    # +x accel: pitch forward; +y accel: roll negative (positive roll tilts to -y)
    assert pitch[0] == pytest.approx(0.1) and roll[0] == pytest.approx(0.0)
    assert roll[1] == pytest.approx(-0.1) and pitch[1] == pytest.approx(0.0)
    # yawed 90 deg, world +y is body +x: pitch
    assert pitch[2] == pytest.approx(0.1) and roll[2] == pytest.approx(0.0, abs=1e-12)
    assert thrust[0] == pytest.approx(0.032 * G / math.cos(0.1))
    assert thrust[3] == pytest.approx(0.032 * (G + 1.0))
    assert not tsat.any() and not thsat.any()


def test_small_angle_mapping_saturates_keeping_direction():
    a = np.array([[3 * G, 4 * G, 0.0], [0, 0, 50.0]])
    roll, pitch, thrust, tsat, thsat = accel_to_attitude(a, np.zeros(2), np.full(2, 0.03), 0.3, 0.5)
    assert math.hypot(roll[0], pitch[0]) == pytest.approx(0.3)
    assert pitch[0] / -roll[0] == pytest.approx(np.arctan(3) / np.arctan(4))
    assert tsat.tolist() == [True, False] and thsat.tolist() == [False, True] and thrust[1] == 0.5


def test_wrap_angle():
    assert wrap_angle(np.array([3 * np.pi / 2, -3 * np.pi / 2, 0.1])) == pytest.approx([-np.pi / 2, np.pi / 2, 0.1])


# ---- eq. 15 -------------------------------------------------------------------------------
def test_eq15_cross_track_error_by_hand():
    a = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    t = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    x = np.array([[0.5, 0.2, -0.1], [1.3, 1.5, 0.4]])
    e, along = cross_track(x, a, t)
    assert e == pytest.approx(np.array([[0.0, -0.2, 0.1], [-0.3, 0.0, -0.4]]))
    assert np.linalg.norm(e, axis=1) == pytest.approx([math.hypot(0.2, 0.1), 0.5])
    assert along == pytest.approx([0.5, 0.5])


def test_segment_switch_at_c_error_from_end_plane():
    W, T, _ = pack_paths([np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0]])], 3)
    for xpos, expect in ((0.94, 0), (0.96, 1)):
        idx, rem = advance_segments(np.array([[xpos, 0.3, 0.0]]), W, T, np.array([0]), np.array([2]), 0.05)
        assert idx[0] == expect
    # on the last segment, finished once within c_error of the end plane; speed ramps down
    S = np.array([[0.5, 0.5]])
    _, e, vff, fin = follow(np.array([[1.1, 0.5, 0.0]]), W, T, S, np.array([1]), np.array([2]), 0.05, 0.5)
    assert not fin[0] and e[0] == pytest.approx([-0.1, 0, 0]) and vff[0] == pytest.approx([0, 0.5, 0])
    _, _, vff, fin = follow(np.array([[1.0, 0.99, 0.0]]), W, T, S, np.array([1]), np.array([2]), 0.05, 0.5)
    assert fin[0] and vff[0, 1] == pytest.approx(math.sqrt(2 * 0.5 * 0.01))


# ---- Appendix D ---------------------------------------------------------------------------
@pytest.mark.parametrize("pts, centre, r", [
    (((1, 0), (0, 1), (-1, 0)), (0, 0), 1.0),
    (((2, 1), (1, 2), (0, 1)), (1, 1), 1.0),
    (((0, 0), (4, 0), (0, 3)), (2, 1.5), 2.5),
])
def test_circumcircle_2d_determinant_form(pts, centre, r):
    c, rr = circumcircle_2d(*[np.array(p, float) for p in pts])
    assert rr == pytest.approx(r) and c == pytest.approx(centre)
    assert circumradius(*[np.array(p, float) for p in pts]) == pytest.approx(r)


def test_circumradius_3d_and_collinear():
    r = circumradius(np.array([1.0, 0, 0]), np.array([0.0, 1, 0]), np.array([0.0, 0, 1]))
    assert r == pytest.approx(math.sqrt(2.0 / 3.0))  # equilateral, side sqrt 2: r = side / sqrt 3
    # a circle of radius 2 tilted out of the plane
    th = np.array([0.0, 0.7, 2.0])
    u, w = np.array([1.0, 0, 0]), np.array([0.0, 1, 1]) / math.sqrt(2)
    p = 2.0 * (np.cos(th)[:, None] * u + np.sin(th)[:, None] * w) + np.array([5.0, -1, 3])
    assert circumradius(p[0], p[1], p[2]) == pytest.approx(2.0)
    assert circumradius(np.array([0.0, 0, 0]), np.array([1.0, 1, 1]), np.array([3.0, 3, 3])) == np.inf
    c, rr = circumcircle_2d(np.array([0.0, 0]), np.array([1.0, 1]), np.array([2.0, 2]))
    assert rr == np.inf and np.all(np.isnan(c))


def test_waypoint_radii_on_a_circle():
    th = np.linspace(0, np.pi, 20)
    w = np.stack((0.7 * np.cos(th), 0.7 * np.sin(th), np.ones_like(th)), axis=1)
    r = waypoint_radii(w)
    assert r[0] == np.inf and r[-1] == np.inf and r[1:-1] == pytest.approx(0.7)


# ---- eq. 16 -------------------------------------------------------------------------------
def test_f_of_r_limits_by_hand():
    vmax, vmin, c = 0.6, 0.1, 0.2  # delta = 0.5, f reaches 0 at r = c / delta = 0.4 m
    r = np.array([np.inf, 0.8, 0.4, 0.2, 1e-3])
    assert f_of_r(r, vmax, vmin, c) == pytest.approx([0.5, 0.25, 0.0, 0.0, 0.0])
    prof = ProfileConfig(v_max=vmax, v_min=vmin, c=c)
    assert desired_speed(r, prof) == pytest.approx([0.6, 0.35, 0.1, 0.1, 0.1])


def test_fig9_profile_mapping():
    vmax, vmin, c = fig9_profile(1.0)
    assert (vmax, vmin, c) == pytest.approx((0.065 * G, 0.015 * G, 0.15 * G))
    p = ProfileConfig()
    assert (p.v_max, p.v_min, p.c) == pytest.approx((vmax, vmin, c))


def test_segment_speeds_straight_and_corner():
    prof = ProfileConfig(v_max=0.6, v_min=0.1, c=0.2, decel=0.0)
    straight = np.stack((np.linspace(0, 2, 5), np.zeros(5), np.ones(5)), axis=1)
    assert segment_speeds(straight, prof) == pytest.approx(np.full(4, 0.6))
    # right-angle corner at (1, 0) with neighbours 0.1 m away: r = 0.1 / sqrt 2 -> v_min
    corner = np.array([[0, 0, 1], [0.9, 0, 1], [1.0, 0, 1], [1.0, 0.1, 1], [1.0, 1.0, 1]], float)
    s = segment_speeds(corner, prof)
    assert s[1] == pytest.approx(0.1) and s[2] == pytest.approx(0.1)
    # with a deceleration limit the straight run-in is capped: v_i = sqrt(v_{i+1}^2 + 2 a L_i)
    runin = np.array([[0, 0, 1], [0.45, 0, 1], [0.9, 0, 1], [1.0, 0, 1], [1.0, 0.1, 1], [1.0, 1.0, 1]], float)
    assert segment_speeds(runin, prof)[:3] == pytest.approx([0.6, 0.6, 0.1])
    s2 = segment_speeds(runin, ProfileConfig(v_max=0.6, v_min=0.1, c=0.2, decel=0.1))
    assert s2[:3] == pytest.approx([math.sqrt(0.1 + 0.09), math.sqrt(0.01 + 0.09), 0.1])
