"""State estimation on mocap poses: one constant-velocity Kalman filter per drone.

Model per axis: state (position, velocity), F = [[1, dt], [0, 1]], white-noise
acceleration Q = filterpy's `Q_discrete_white_noise(2, dt, accel_std^2)`, measurement of
position with R = meas_std^2. The three axes and all drones share F, Q and R, so the filters
are run as one batch: state (n, 3, 2), covariance (n, 2, 2) (identical for the three axes of a
drone). This is exactly filterpy's `KalmanFilter.predict/update` per drone (tests compare them
number for number) but one tick for 50 drones costs microseconds instead of ~3 ms.

Missing poses (NaN rows) only predict: the filter coasts through dropouts. A pose further
from the prediction than `gate_margin + max_accel * age^2 / 2` (age: time since the last
accepted pose) is physically impossible, rejected and logged; after `reacquire_after`
rejections in a row the filter restarts on the new pose (the drone really is there).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from filterpy.common import Q_discrete_white_noise

from .config import ControlConfig, EstimatorConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Rejection:
    """A mocap pose the outlier gate refused."""

    name: str
    t: float
    position: np.ndarray
    predicted: np.ndarray
    jump: float  # m, distance from the prediction
    gate: float  # m, the largest jump physics allows here


@dataclass
class Estimate:
    """Fleet state estimate at one tick; arrays over drones."""

    t: float
    position: np.ndarray  # (n, 3) m, NaN for drones never seen
    velocity: np.ndarray  # (n, 3) m/s
    yaw: np.ndarray  # (n,) rad
    valid: np.ndarray  # (n,) bool: seen and last accepted pose younger than max_pose_age
    pose_age: np.ndarray  # (n,) s since the last accepted pose (inf if never)
    rejected: list[Rejection] = field(default_factory=list)
    reacquired: list[str] = field(default_factory=list)


class FleetEstimator:
    """Batched Kalman filters for drones `names`, nominal step `dt` (s)."""

    def __init__(self, names: list[str], config: ControlConfig | EstimatorConfig | None = None, dt: float = 0.01):
        cfg = config.estimator if isinstance(config, ControlConfig) else (config or EstimatorConfig())
        self.cfg = cfg
        self.names = list(names)
        self.dt = float(dt)
        n = len(self.names)
        self.x = np.zeros((n, 3, 2))  # per axis: position, velocity
        self.P = np.tile(np.diag([cfg.meas_std ** 2, 1.0]), (n, 1, 1))
        self.yaw = np.zeros(n)
        self.seen = np.zeros(n, dtype=bool)
        self.last_accept = np.full(n, -np.inf)
        self.reject_count = np.zeros(n, dtype=int)
        self.t: float | None = None
        self._R = cfg.meas_std ** 2
        self._q_cache: dict[float, np.ndarray] = {}

    def _Q(self, dt: float) -> np.ndarray:
        key = round(dt, 9)
        q = self._q_cache.get(key)
        if q is None:
            q = Q_discrete_white_noise(dim=2, dt=dt, var=self.cfg.accel_std ** 2)
            if len(self._q_cache) > 64:
                self._q_cache.clear()
            self._q_cache[key] = q
        return q

    def predict(self, dt: float) -> None:
        """Advance all filters by dt (s)."""
        if dt <= 0:
            return
        F = np.array([[1.0, dt], [0.0, 1.0]])
        self.x = self.x @ F.T  # x_axis <- F x_axis
        self.P = F @ self.P @ F.T + self._Q(dt)

    def update(self, t: float, positions: np.ndarray, yaws: np.ndarray | None = None) -> Estimate:
        """Predict to time t, fuse the new poses (NaN rows: none), return the estimate."""
        z = np.asarray(positions, dtype=float).reshape(len(self.names), 3)
        if self.t is not None:
            self.predict(t - self.t)
        self.t = t
        has = np.all(np.isfinite(z), axis=1)
        rejected: list[Rejection] = []
        reacquired: list[str] = []
        new = has & ~self.seen
        if new.any():
            self._reset(new, z)
        old = has & ~new
        if old.any():
            pred = self.x[:, :, 0]
            jump = np.linalg.norm(z - pred, axis=1)
            age = t - self.last_accept
            gate = self.cfg.gate_margin + 0.5 * self.cfg.max_accel * age * age
            bad = old & (jump > gate)
            good = old & ~bad
            if bad.any():
                self.reject_count[bad] += 1
                again = bad & (self.reject_count >= self.cfg.reacquire_after)
                for i in np.flatnonzero(bad & ~again):
                    rej = Rejection(self.names[i], t, z[i].copy(), pred[i].copy(), float(jump[i]), float(gate[i]))
                    rejected.append(rej)
                    log.warning("mocap outlier for %s at t=%.3f: jump %.3f m > %.3f m allowed; pose dropped",
                                rej.name, t, rej.jump, rej.gate)
                if again.any():
                    for i in np.flatnonzero(again):
                        reacquired.append(self.names[i])
                        log.warning("estimator for %s restarted on mocap after %d rejected poses",
                                    self.names[i], self.reject_count[i])
                    self._reset(again, z)
            if good.any():
                self._correct(good, z)
        if yaws is not None:
            y = np.asarray(yaws, dtype=float)
            ok = has & np.isfinite(y) & self.seen
            self.yaw[ok] = y[ok]
        return self.estimate(t, rejected, reacquired)

    def _reset(self, mask: np.ndarray, z: np.ndarray) -> None:
        self.x[mask, :, 0] = z[mask]
        self.x[mask, :, 1] = 0.0
        self.P[mask] = np.diag([self._R, 1.0])
        self.seen[mask] = True
        self.last_accept[mask] = self.t
        self.reject_count[mask] = 0

    def _correct(self, mask: np.ndarray, z: np.ndarray) -> None:
        P = self.P[mask]  # (m, 2, 2), H = [1, 0]
        S = P[:, 0, 0] + self._R
        K = P[:, :, 0] / S[:, None]  # (m, 2)
        innov = z[mask] - self.x[mask, :, 0]  # (m, 3)
        self.x[mask] += innov[:, :, None] * K[:, None, :]
        IKH = np.eye(2)[None] - K[:, :, None] * np.array([1.0, 0.0])[None, None, :]
        # Joseph form, as filterpy's update: (I-KH) P (I-KH)' + K R K'
        self.P[mask] = IKH @ P @ IKH.transpose(0, 2, 1) + self._R * K[:, :, None] * K[:, None, :]
        self.last_accept[mask] = self.t
        self.reject_count[mask] = 0

    def estimate(self, t: float, rejected: list[Rejection] | None = None,
                 reacquired: list[str] | None = None) -> Estimate:
        age = np.where(self.seen, t - self.last_accept, np.inf)
        pos = np.where(self.seen[:, None], self.x[:, :, 0], np.nan)
        vel = np.where(self.seen[:, None], self.x[:, :, 1], 0.0)
        valid = self.seen & (age <= self.cfg.max_pose_age)
        return Estimate(t, pos, vel, self.yaw.copy(), valid, age, rejected or [], reacquired or [])


def yaw_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Yaw (rad) of quaternions (..., 4) in (x, y, z, w) order, ZYX convention."""
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
