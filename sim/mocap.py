"""Simulated motion capture: a `drivers.base.PoseSource` fed by the world's true poses.

The world records the true pose of every drone at the mocap rate (sim/kernel.py ring
buffer). `latest()` turns the frames that have "arrived" (frame time + latency <= now)
into measurements: Gaussian position noise (config.mocap_noise, m std; a matching small
attitude noise), frames lost with probability config.mocap_dropout per body and frame,
plus the `mocap_dropout` fault's fraction. Timestamps are the frame's sim time. A body
unseen for more than `DROPOUT_EVENT_S` raises a "mocap_dropout" world event, and
"mocap_recovered" when it comes back.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from drivers.base import Pose
from sim import kernel
from sim.config import SimConfig
from sim.world import SimWorld

DROPOUT_EVENT_S = 0.1


@njit(cache=True, error_model="numpy")
def _measure(ring, slot, idx, noise, sigma, keep, tf, pos, quat, t, seen):
    """One mocap frame: true pose of ring[slot] plus N(0, sigma) position noise and a matching
    small attitude noise, written for the bodies in `keep` (the others were dropped)."""
    for j in range(idx.shape[0]):
        if not keep[j]:
            continue
        src = ring[slot, idx[j]]
        for a in range(3):
            pos[j, a] = src[a] + sigma * noise[j, a]
        qx = src[3] + 0.5 * sigma * noise[j, 3]
        qy = src[4] + 0.5 * sigma * noise[j, 4]
        qz = src[5] + 0.5 * sigma * noise[j, 5]
        qw = src[6]
        inv = 1.0 / np.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        quat[j, 0] = qx * inv
        quat[j, 1] = qy * inv
        quat[j, 2] = qz * inv
        quat[j, 3] = qw * inv
        t[j] = tf
        seen[j] = True


def _pose(t: float, position: np.ndarray, quaternion: np.ndarray) -> Pose:
    """Pose(t, position, quaternion) without the frozen-dataclass __init__ (~5x cheaper;
    Pose has no __post_init__ or slots), since every body gets a new one each mocap frame."""
    p = object.__new__(Pose)
    p.__dict__.update(t=t, position=position, quaternion=quaternion)
    return p


class SimMocap:
    """PoseSource over `world` for the bodies `names` (default: every drone, same names)."""

    def __init__(self, world: SimWorld, names: list[str] | None = None, config: SimConfig | None = None,
                 seed: int | None = None) -> None:
        self.world = world
        self.config = config or world.config
        self.names = list(names) if names is not None else list(world.names)
        # pose times are capture times; a frame reaches the station this much later (a real
        # mocap driver stamps arrival times and has no such attribute)
        self.arrival_delay = self.config.mocap_latency
        self._idx = np.array([world.index(nm) for nm in self.names], dtype=np.int64)
        self._all = np.ones(len(self.names), dtype=bool)
        m = len(self.names)
        base = self.config.seed if seed is None else seed
        self._rng = np.random.default_rng(np.random.SeedSequence([int(base), 0x6D6F636170]))
        self._next = 0  # next world frame counter to process
        self.t = np.full(m, -np.inf)  # time of the last delivered frame per body
        self.pos = np.zeros((m, 3))
        self.quat = np.tile([0.0, 0.0, 0.0, 1.0], (m, 1))
        self.seen = np.zeros(m, dtype=bool)
        self._reported = np.zeros(m, dtype=bool)
        self._any_reported = False  # == self._reported.any()
        self._poses: dict[str, Pose] = {}
        self._stale = False
        self.closed = False
        # load the compiled kernel now, not at the first frame inside the fleet loop (~4 ms)
        _measure(self.world.ring, 0, self._idx[:0], np.zeros((0, 6)), 0.0, self._all[:0], 0.0,
                 np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0), np.zeros(0, dtype=bool))

    def _process(self) -> None:
        w = self.world
        total = int(w.counters[kernel.C_RING])
        if self._next >= total:  # no new frame recorded since the last call
            return
        nring = len(w.ring)
        self._next = max(self._next, total - nring + 1)
        now = w.t + 1e-9
        lat = self.config.mocap_latency
        sigma = self.config.mocap_noise
        m = len(self.names)
        changed = False
        while self._next < total:
            slot = self._next % nring
            step = int(w.ring_step[slot])
            tf = step * w.dt
            if tf + lat > now:
                break
            self._next += 1
            noise = self._rng.standard_normal((m, 6))
            p_drop = self.config.mocap_dropout
            if p_drop > 0 or w.faults.has_kind("mocap_dropout"):
                p = np.maximum(p_drop, w.mocap_dropout_at(step)[self._idx])
                keep = self._rng.random(m) >= p
                _measure(w.ring, slot, self._idx, noise, sigma, keep, tf, self.pos, self.quat, self.t, self.seen)
                self._dropout_events(tf, keep)
            else:
                _measure(w.ring, slot, self._idx, noise, sigma, self._all, tf, self.pos, self.quat, self.t, self.seen)
                if self._any_reported:
                    self._dropout_events(tf, self._all)
            changed = True
        if changed:
            self._stale = True  # Pose objects are made when someone asks for them (`latest`)

    def _dropout_events(self, tf: float, keep: np.ndarray) -> None:
        back = keep & self._reported
        gone = ~keep & ~self._reported & self.seen & (tf - self.t >= DROPOUT_EVENT_S - 1e-9)
        for j in back.nonzero()[0]:
            self.world.emit(self.names[j], "mocap_recovered", "motion capture sees the body again", tf)
        for j in gone.nonzero()[0]:
            self.world.emit(self.names[j], "mocap_dropout",
                            f"no motion capture frame for {DROPOUT_EVENT_S:g} s", tf)
        self._reported = (self._reported & ~keep) | gone
        self._any_reported = bool(self._reported.any())

    def latest(self) -> dict[str, Pose]:
        """Most recent measured pose of each body seen so far (bodies never seen are absent)."""
        if not self.closed:
            self._process()
        if self._stale:
            self._stale = False
            pos, quat = self.pos.copy(), self.quat.copy()  # rows handed out as Pose arrays
            seen, ts = self.seen.tolist(), self.t.tolist()
            for j, name in enumerate(self.names):
                if seen[j]:
                    self._poses[name] = _pose(ts[j], pos[j], quat[j])
        return dict(self._poses)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(t (m,), positions (m, 3), quaternions (m, 4), seen (m,)) in `names` order, no Pose objects
        (the fleet loop's fast path: `drivers.base.PoseArrays`)."""
        if not self.closed:
            self._process()
        return self.t.copy(), self.pos.copy(), self.quat.copy(), self.seen.copy()

    def close(self) -> None:
        self.closed = True
