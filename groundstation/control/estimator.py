"""State estimation on mocap poses: one constant-velocity Kalman filter per drone.

Model per axis: state (position, velocity), F = [[1, dt], [0, 1]], white-noise
acceleration Q = filterpy's `Q_discrete_white_noise(2, dt, accel_std^2)`, measurement of
position with R = meas_std^2. The three axes and all drones share F, Q and R, so the filters
are run as one batch: state (n, 3, 2), covariance (n, 2, 2) (identical for the three axes of a
drone). This is exactly filterpy's `KalmanFilter.predict/update` per drone (tests compare them
number for number) but one tick for 50 drones costs microseconds instead of ~3 ms; the
per-drone arithmetic runs compiled in kernel.kf_tick.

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

from groundstation.control import kernel
from groundstation.control.config import ControlConfig, EstimatorConfig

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
        self._Q0 = np.zeros((2, 2))

    def _Q(self, dt: float) -> np.ndarray:
        key = round(dt, 9)
        q = self._q_cache.get(key)
        if q is None:
            q = Q_discrete_white_noise(dim=2, dt=dt, var=self.cfg.accel_std ** 2)
            if len(self._q_cache) > 64:
                self._q_cache.clear()
            self._q_cache[key] = q
        return q

    def update(self, t: float, positions: np.ndarray, yaws: np.ndarray | None = None) -> Estimate:
        """Predict to time t, fuse the new poses (NaN rows: none), return the estimate."""
        z = np.ascontiguousarray(np.asarray(positions, dtype=float).reshape(len(self.names), 3))
        dt = 0.0 if self.t is None else t - self.t
        self.t = t
        n = len(self.names)
        status = np.zeros(n, dtype=np.int64)
        jump = np.zeros(n)
        gate = np.zeros(n)
        c = self.cfg
        kernel.kf_tick(self.x, self.P, z, dt, self._Q(dt) if dt > 0 else self._Q0, self._R, self.seen,
                       self.last_accept, self.reject_count, float(t), c.gate_margin, c.max_accel,
                       c.reacquire_after, status, jump, gate)
        rejected: list[Rejection] = []
        reacquired: list[str] = []
        if np.count_nonzero(status >= kernel.ST_REJECT):
            for i in (status == kernel.ST_REJECT).nonzero()[0]:
                rej = Rejection(self.names[i], t, z[i].copy(), self.x[i, :, 0].copy(), float(jump[i]), float(gate[i]))
                rejected.append(rej)
                log.warning("mocap outlier for %s at t=%.3f: jump %.3f m > %.3f m allowed; pose dropped",
                            rej.name, t, rej.jump, rej.gate)
            for i in (status == kernel.ST_REACQUIRE).nonzero()[0]:
                reacquired.append(self.names[i])
                log.warning("estimator for %s restarted on mocap after %d rejected poses", self.names[i],
                            c.reacquire_after)
        if yaws is not None:
            y = np.asarray(yaws, dtype=float)
            ok = np.isfinite(y) & self.seen & np.all(np.isfinite(z), axis=1)
            self.yaw[ok] = y[ok]
        return self.estimate(t, rejected, reacquired)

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
