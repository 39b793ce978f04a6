"""Test double (not the simulator): point mass with first-order attitude lag, drag and mocap.

Used by the fast closed-loop tests; the same `Loop` flies the real simulator in
test_closed_loop_sim.py. Implements the three faces the loop uses: a clock listener
(`advance(t)`), drivers with `send_attitude`, and a pose source with `latest()`.
"""
from __future__ import annotations

import numpy as np

from drivers.base import Pose

G = 9.81


class LagPlant:
    def __init__(self, starts: np.ndarray, mass: float = 0.032, drag: float = 0.0071, tau_att: float = 0.08,
                 physics_rate: float = 1000.0, mocap_rate: float = 100.0, noise: float = 0.0005, seed: int = 0):
        self.n = len(starts)
        self.p = np.asarray(starts, float).copy()
        self.v = np.zeros((self.n, 3))
        self.att = np.zeros((self.n, 2))  # roll, pitch
        self.yaw = np.zeros(self.n)
        self.sp = np.zeros((self.n, 4))
        self.unlocked = np.zeros(self.n, bool)
        self.m, self.c, self.tau = mass, drag, tau_att
        self.h = 1.0 / physics_rate
        self.mocap_dt = 1.0 / mocap_rate
        self.t = 0.0
        self.rng = np.random.default_rng(seed)
        self.noise = noise
        self._poses: dict[str, Pose] = {}
        self._next_frame = 0.0
        self.names = [f"cf{i}" for i in range(self.n)]
        self.drivers = {name: _Driver(self, i, name) for i, name in enumerate(self.names)}
        self.min_distance = np.inf

    def advance(self, t: float) -> None:
        while self.t < t - 1e-12:
            h = min(self.h, t - self.t)
            thrust = np.where(self.unlocked, self.sp[:, 3], 0.0)
            self.att += (self.sp[:, :2] - self.att) * (h / self.tau)
            self.yaw += self.sp[:, 2] * h
            r, p, y = self.att[:, 0], self.att[:, 1], self.yaw
            dirn = np.stack((np.cos(r) * np.sin(p) * np.cos(y) + np.sin(r) * np.sin(y),
                             np.cos(r) * np.sin(p) * np.sin(y) - np.sin(r) * np.cos(y),
                             np.cos(r) * np.cos(p)), axis=1)
            a = dirn * (thrust / self.m)[:, None] - np.array([0, 0, G]) - (self.c / self.m) * self.v
            self.v += a * h
            self.p += self.v * h
            ground = self.p[:, 2] < 0
            self.p[ground, 2] = 0
            self.v[ground] = 0
            self.t += h
            if self.n > 1:
                d = np.linalg.norm(self.p[:, None] - self.p[None], axis=-1) + np.eye(self.n) * 1e9
                self.min_distance = min(self.min_distance, float(d.min()))
            if self.t >= self._next_frame - 1e-12:
                self._next_frame += self.mocap_dt
                for i, name in enumerate(self.names):
                    pos = self.p[i] + self.rng.normal(0, self.noise, 3)
                    q = np.array([0, 0, np.sin(self.yaw[i] / 2), np.cos(self.yaw[i] / 2)])
                    self._poses[name] = Pose(self.t, pos, q)

    def latest(self) -> dict[str, Pose]:
        return dict(self._poses)

    def close(self) -> None:
        pass


class _Driver:
    def __init__(self, plant: LagPlant, i: int, name: str):
        self.plant, self.i, self.name = plant, i, name

    def send_attitude(self, roll, pitch, yaw_rate, thrust):
        if thrust == 0:
            self.plant.unlocked[self.i] = True
        self.plant.sp[self.i] = (roll, pitch, yaw_rate, thrust)
