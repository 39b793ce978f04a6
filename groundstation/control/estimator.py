"""State estimation on mocap poses: one constant-velocity Kalman filter per drone.

Model per axis: state (position, velocity), F = [[1, dt], [0, 1]], white-noise
acceleration Q = filterpy's `Q_discrete_white_noise(2, dt, accel_std^2)`, measurement of
position with R = meas_std^2. The three axes and all drones share F, Q and R, so the filters
are run as one batch: state (n, 3, 2), covariance (n, 2, 2) (identical for the three axes of a
drone). This is exactly filterpy's `KalmanFilter.predict/update` per drone (tests compare them
number for number) but one tick for 50 drones costs microseconds instead of ~3 ms: the
per-drone arithmetic, the yaw update and the estimate's arrays are one compiled call per tick
(kernel.kf_tick, kernel.kf_estimate).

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
        self._q_last: tuple[float, np.ndarray] = (np.nan, self._Q0)
        self._status = np.zeros(n, dtype=np.int64)  # the kernel's per-tick scratch
        self._jump = np.zeros(n)
        self._gate = np.zeros(n)
        self._no_yaw = np.full(n, np.nan)

    def _Q(self, dt: float) -> np.ndarray:
        if dt == self._q_last[0]:  # the loop's dt, every tick
            return self._q_last[1]
        key = round(dt, 9)
        q = self._q_cache.get(key)
        if q is None:
            q = Q_discrete_white_noise(dim=2, dt=dt, var=self.cfg.accel_std ** 2)
            if len(self._q_cache) > 64:
                self._q_cache.clear()
            self._q_cache[key] = q
        self._q_last = (dt, q)
        return q

    def update(self, t: float, positions: np.ndarray, yaws: np.ndarray | None = None) -> Estimate:
        """Predict to time t, fuse the new poses (NaN rows: none), return the estimate."""
        n = len(self.names)
        z = np.ascontiguousarray(positions, dtype=np.float64).reshape(n, 3)
        y = self._no_yaw if yaws is None else np.ascontiguousarray(yaws, dtype=np.float64)
        if y.shape != (n,):
            y = np.ascontiguousarray(np.broadcast_to(y, (n,)))
        dt = 0.0 if self.t is None else t - self.t
        self.t = t
        status, jump, gate = self._status, self._jump, self._gate
        c = self.cfg
        out = self._new_estimate(n)
        bad = kernel.kf_tick(self.x, self.P, z, y, self.yaw, dt, self._Q(dt) if dt > 0 else self._Q0, self._R,
                             self.seen, self.last_accept, self.reject_count, float(t), c.gate_margin, c.max_accel,
                             c.reacquire_after, status, jump, gate, c.max_pose_age, out)
        rejected: list[Rejection] = []
        reacquired: list[str] = []
        if bad:
            for i in (status == kernel.ST_REJECT).nonzero()[0]:
                rej = Rejection(self.names[i], t, z[i].copy(), self.x[i, :, 0].copy(), float(jump[i]), float(gate[i]))
                rejected.append(rej)
                log.warning("mocap outlier for %s at t=%.3f: jump %.3f m > %.3f m allowed; pose dropped",
                            rej.name, t, rej.jump, rej.gate)
            for i in (status == kernel.ST_REACQUIRE).nonzero()[0]:
                reacquired.append(self.names[i])
                log.warning("estimator for %s restarted on mocap after %d rejected poses", self.names[i],
                            c.reacquire_after)
        return Estimate(t, *out, rejected, reacquired)

    @staticmethod
    def _new_estimate(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Fresh arrays for one estimate (consumers keep and amend them): position, velocity,
        yaw, valid, pose age."""
        return np.empty((n, 3)), np.empty((n, 3)), np.empty(n), np.empty(n, dtype=bool), np.empty(n)

    def estimate(self, t: float, rejected: list[Rejection] | None = None,
                 reacquired: list[str] | None = None) -> Estimate:
        """The estimate at time t without a new measurement (kernel.kf_estimate)."""
        out = self._new_estimate(len(self.names))
        kernel.kf_estimate(self.x, self.seen, self.last_accept, self.yaw, float(t), self.cfg.max_pose_age, *out)
        return Estimate(t, *out, rejected or [], reacquired or [])


def yaw_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Yaw (rad) of quaternions (..., 4) in (x, y, z, w) order, ZYX convention."""
    q = np.asarray(q, dtype=float)
    if q.ndim == 2 and q.shape[1] == 4 and q.flags.c_contiguous:  # the fleet's (n, 4): compiled, same arithmetic
        out = np.empty(len(q))
        kernel.quat_yaw(q, out)
        return out
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
