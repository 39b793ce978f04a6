"""Algorithm 1 (IV-D, Fig. 10) by hand, its vectorised 3-D form, and the head-on fix."""
import numpy as np
import pytest

from groundstation.control.avoidance import algorithm1, avoid, side_direction


def test_fig10_example_by_hand():
    # Fig. 10: UAV 1 at the origin wants (1, 1); UAV 2, 0.3 m to its right (+x), wants (-1, 0.5).
    # p^ for 1 is +x: v_norm = 1 > 0 -> keep v_tan p^_tan = (0, 1).
    # p^ for 2 is -x: v_norm = 1 > 0 -> keep (0, 0.5).
    p = np.array([[0.0, 0.0], [0.3, 0.0]])
    v = np.array([[1.0, 1.0], [-1.0, 0.5]])
    out = algorithm1(v, p, np.zeros(2), 0.5)
    assert out == pytest.approx(np.array([[0.0, 1.0], [0.0, 0.5]]))
    # moving apart (negative normal part): unchanged; outside r: unchanged
    assert algorithm1(-v, p, np.zeros(2), 0.5) == pytest.approx(-v)
    assert algorithm1(v, p, np.zeros(2), 0.2) == pytest.approx(v)


def test_algorithm1_body_frames():
    # same scene, drone 1 yawed 90 deg: its body-frame command (1, -1) is world (1, 1)
    p = np.array([[0.0, 0.0], [0.3, 0.0]])
    out = algorithm1(np.array([[1.0, -1.0], [-1.0, 0.5]]), p, np.array([np.pi / 2, 0.0]), 0.5)
    assert out == pytest.approx(np.array([[1.0, 0.0], [0.0, 0.5]]))  # world (0, 1) in body frame


def test_vectorised_matches_printed_algorithm_in_the_plane():
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = rng.integers(2, 8)
        p2 = rng.uniform(0, 1.0, (n, 2))
        v2 = rng.normal(size=(n, 2))
        ref = algorithm1(v2, p2, np.zeros(n), 0.5)
        p3 = np.c_[p2, np.ones(n)]
        out, _ = avoid(p3, np.c_[v2, np.zeros(n)], 0.5, passes=1, bias=0.0)
        assert out[:, :2] == pytest.approx(ref, abs=1e-12) and out[:, 2] == pytest.approx(0.0)


def test_3d_vertical_pair():
    p = np.array([[0.0, 0, 1.0], [0.0, 0, 1.3]])
    v = np.array([[0.2, 0.0, 0.5], [0.0, 0.0, 0.5]])
    out, mod = avoid(p, v, 0.5)
    assert out == pytest.approx(np.array([[0.2, 0, 0], [0, 0, 0.5]]))
    assert mod.tolist() == [True, False]


def test_head_on_report_freezes_bias_sidesteps_to_the_right():
    p = np.array([[0.0, 0, 1], [0.4, 0, 1]])
    v = np.array([[0.5, 0, 0], [-0.5, 0, 0]])
    frozen, _ = avoid(p, v, 0.5, bias=0.0)
    assert frozen == pytest.approx(np.zeros((2, 3)))  # the weakness of section VIII
    out, _ = avoid(p, v, 0.5, bias=1.0)
    # drone 0 heads +x: its right is -y; drone 1 heads -x: its right is +y
    assert out == pytest.approx(np.array([[0, -0.5, 0], [0, 0.5, 0]]))
    assert side_direction(np.array([0.0, 0.0, 1.0])) == pytest.approx([0.0, 1.0, 0.0])


def test_a_pull_back_to_the_path_cannot_cancel_the_sidestep():
    """The demo's deadlock: two drones 0.45 m apart face to face on slow paths (0.147 m/s),
    each one's cross-track pull (kp * e, to its left) equal to the sidestep (bias * v_n), so
    both stood still for good. While closing on a neighbour, no speed to its left is kept."""
    p = np.array([[0.0, 0, 1], [0.45, 0, 1]])
    v = np.array([[0.147, 0.147, 0], [-0.147, -0.147, 0]])  # approach + pull to the left (+y for drone 0)
    out, mod = avoid(p, v, 0.5, bias=1.0)
    assert mod.all()
    assert out[0] == pytest.approx([0.0, -0.147, 0.0])  # to its right, at the removed approach speed
    assert out[1] == pytest.approx([0.0, 0.147, 0.0])
    moving_apart = np.array([[-0.1, 0.2, 0], [0.1, -0.2, 0]])  # not closing in: left alone
    out, mod = avoid(p, moving_apart, 0.5, bias=1.0)
    assert out == pytest.approx(moving_apart) and not mod.any()


def test_passes_respect_every_neighbour_and_inactive_ignored():
    rng = np.random.default_rng(7)
    p = rng.uniform(0, 0.8, (12, 3))
    v = rng.normal(size=(12, 3))
    out, _ = avoid(p, v, 0.5, bias=0.5, passes=4)
    d = p[None] - p[:, None]
    dist = np.linalg.norm(d, axis=-1)
    ph = d / np.where(dist > 0, dist, 1)[..., None]
    vn = np.einsum("nik,nk->ni", ph, out)
    near = (dist < 0.5) & ~np.eye(12, dtype=bool)
    one, _ = avoid(p, v, 0.5, bias=0.5, passes=1)
    vn1 = np.einsum("nik,nk->ni", ph, one)
    assert vn[near].max() <= vn1[near].max() + 1e-12
    assert vn[near].max() < 0.05 * np.abs(v).max()
    act = np.ones(12, bool)
    act[0] = False
    o2, m2 = avoid(p, v, 0.5, active=act)
    assert o2[0] == pytest.approx(v[0]) and not m2[0]


def test_repulsion_only_inside_safe_distance():
    v = np.zeros((2, 3))
    # 0.4 m apart: inside r = 0.5 but outside the 0.35 m safe distance -> hovering side by side is fine
    out, mod = avoid(np.array([[0.0, 0, 1], [0.4, 0, 1]]), v, 0.5, repulsion=2.0, r_safe=0.35)
    assert not mod.any() and out == pytest.approx(v)
    # 0.25 m apart: both must move apart at 2 * (0.35 - 0.25) = 0.2 m/s
    out, mod = avoid(np.array([[0.0, 0, 1], [0.25, 0, 1]]), v, 0.5, repulsion=2.0, r_safe=0.35)
    assert mod.all() and out[:, 0] == pytest.approx([-0.2, 0.2])
