"""FleetEstimator: equals filterpy's KalmanFilter, bridges dropouts, rejects impossible jumps."""
import numpy as np
import pytest
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from scipy.linalg import block_diag

from groundstation.control.config import ControlConfig, EstimatorConfig
from groundstation.control.estimator import FleetEstimator, yaw_from_quaternion


def _filterpy_cv(cfg: EstimatorConfig, z0, dt):
    kf = KalmanFilter(dim_x=6, dim_z=3)  # state [x, vx, y, vy, z, vz]
    kf.x = np.array([z0[0], 0, z0[1], 0, z0[2], 0], float)
    kf.P = block_diag(*[np.diag([cfg.meas_std ** 2, 1.0])] * 3)
    kf.F = block_diag(*[np.array([[1, dt], [0, 1]])] * 3)
    kf.Q = block_diag(*[Q_discrete_white_noise(2, dt, cfg.accel_std ** 2)] * 3)
    kf.H = np.zeros((3, 6))
    kf.H[0, 0] = kf.H[1, 2] = kf.H[2, 4] = 1
    kf.R = np.eye(3) * cfg.meas_std ** 2
    return kf


def test_matches_filterpy_per_drone_including_dropouts():
    cfg = EstimatorConfig()
    rng = np.random.default_rng(0)
    dt = 0.01
    n = 3
    est = FleetEstimator(["a", "b", "c"], cfg, dt)
    truth = rng.uniform(0, 2, (n, 3))
    vel = rng.normal(0, 0.3, (n, 3))
    kfs = None
    for k in range(200):
        t = k * dt
        z = truth + vel * t + rng.normal(0, cfg.meas_std, (n, 3))
        drop = rng.random(n) < 0.2
        z[drop] = np.nan
        if k == 0:
            z[:] = truth
        e = est.update(t, z, np.zeros(n))
        if kfs is None:
            kfs = [_filterpy_cv(cfg, z[i], dt) for i in range(n)]
            continue
        for i, kf in enumerate(kfs):
            kf.predict()
            if np.all(np.isfinite(z[i])):
                kf.update(z[i])
            assert e.position[i] == pytest.approx(kf.x[[0, 2, 4]], abs=1e-10)
            assert e.velocity[i] == pytest.approx(kf.x[[1, 3, 5]], abs=1e-10)


def test_bridges_a_03s_dropout_within_5cm():
    """Drone flying a 1 m circle at 0.5 m/s (0.25 m/s^2); mocap lost for 0.3 s."""
    cfg = ControlConfig()
    dt = 0.01
    est = FleetEstimator(["cf1"], cfg, dt)
    rng = np.random.default_rng(1)
    worst = 0.0
    for k in range(400):
        t = k * dt
        w = 0.5 * t
        p = np.array([[np.cos(w), np.sin(w), 1.0]])
        z = p + rng.normal(0, 0.001, p.shape)
        if 2.0 <= t < 2.3:
            z[:] = np.nan
        e = est.update(t, z, np.zeros(1))
        if 2.0 <= t < 2.3:
            assert e.valid[0] and e.pose_age[0] == pytest.approx(t - 1.99, abs=1e-9)
            worst = max(worst, float(np.linalg.norm(e.position[0] - p[0])))
    assert 0 < worst < 0.05, worst


def test_rejects_impossible_jump_and_reacquires():
    cfg = EstimatorConfig(reacquire_after=5)
    est = FleetEstimator(["a", "b"], cfg, 0.01)
    for k in range(50):
        e = est.update(k * 0.01, np.array([[0.0, 0, 1], [1.0, 1, 1]]), np.zeros(2))
    e = est.update(0.50, np.array([[0.5, 0, 1], [1.0, 1, 1]]), np.zeros(2))  # 0.5 m in 10 ms
    assert [r.name for r in e.rejected] == ["a"] and e.rejected[0].jump == pytest.approx(0.5)
    assert e.position[0] == pytest.approx([0, 0, 1], abs=1e-6)
    # a plausible move is accepted
    e = est.update(0.51, np.array([[0.005, 0, 1], [1.0, 1, 1]]), np.zeros(2))
    assert not e.rejected and e.position[0, 0] > 0.0
    # the body really moved (e.g. carried): after 5 consistent rejections the filter restarts there
    for k in range(5):
        e = est.update(0.52 + 0.01 * k, np.array([[2.0, 0, 1], [1.0, 1, 1]]), np.zeros(2))
    assert e.reacquired == ["a"] and e.position[0] == pytest.approx([2, 0, 1])


def test_validity_age_and_never_seen():
    est = FleetEstimator(["a", "b"], EstimatorConfig(max_pose_age=0.2), 0.01)
    e = est.update(0.0, np.array([[0.0, 0, 0], [np.nan] * 3]), np.array([0.3, np.nan]))
    assert e.valid.tolist() == [True, False] and np.isnan(e.position[1]).all() and e.pose_age[1] == np.inf
    assert e.yaw[0] == pytest.approx(0.3)
    e = est.update(0.3, np.full((2, 3), np.nan), None)
    assert e.valid.tolist() == [False, False] and e.pose_age[0] == pytest.approx(0.3)


def test_yaw_from_quaternion():
    a = 0.7
    q = np.array([[0, 0, np.sin(a / 2), np.cos(a / 2)], [0, 0, 0, 1.0]])
    assert yaw_from_quaternion(q) == pytest.approx([a, 0.0])
