"""The tick's telemetry: a snapshot of the fleet's arrays, encoded and published.

The loop thread only copies what a tick produced into a `TickSnapshot` (a few array copies,
~20 us for 50 drones) right after the setpoints left; encoding (orjson), recording and
putting on the bus happen in `TelemetryPublisher`'s own thread when the loop is paced to the
wall clock, so no lost time slice there delays a setpoint. In a lockstep simulation they
happen inline, in order (deterministic, nothing to wait for at the end).

Per tick: one `FleetTelemetry` (every drone, as arrays) on `<prefix>/fleet/telemetry`, and
the per-drone DronePose / DroneState / Setpoint on their own keys every `every`-th tick
(`[station] drone_telemetry_rate`; every tick by default). A drone without a pose fix gets
no DronePose. Nothing is dropped: if the thread falls behind, snapshots wait in its queue
(`backlog` says how many) and `close` publishes every one before it returns.
"""
from __future__ import annotations

import logging
import queue
import threading
from dataclasses import dataclass
from typing import Callable

import numpy as np

from groundstation.bus.tick_encoder import TickEncoder

log = logging.getLogger(__name__)

PublishMany = Callable[[list[str], list[bytes]], None]


@dataclass(frozen=True)
class TickSnapshot:
    """What one tick produced (copies: the loop goes on changing its arrays)."""

    t: float
    valid: np.ndarray  # (n,) bool
    position: np.ndarray  # (n, 3) m
    velocity: np.ndarray  # (n, 3) m/s
    yaw: np.ndarray  # (n,) rad
    quaternion: np.ndarray  # (n, 4)
    pose_age: np.ndarray  # (n,) s
    states: list[str]
    onboard: list[str]
    battery_v: list[float]
    link_quality: list[float]
    connected: list[bool]
    target: np.ndarray  # (n, 3) m
    cross_track_error: np.ndarray  # (n,) m
    tasks: list[str]
    kinds: np.ndarray  # (n,) setpoint kind codes (tick_encoder.SETPOINT_KINDS)
    attitude: np.ndarray  # (n, 4) roll, pitch, yaw rate, thrust (0 unless attitude)
    velocity_setpoint: np.ndarray  # (n, 3) m/s (0 unless velocity)


class TelemetryPublisher:
    """Encodes snapshots and hands them to `publish_many(keys, payloads)`, in a thread of its
    own (`threaded`) or inline."""

    def __init__(self, encoder: TickEncoder, publish_many: PublishMany, fleet_key: str, pose_keys: list[str],
                 state_keys: list[str], setpoint_keys: list[str], every: int = 1, threaded: bool = False) -> None:
        if every < 1:
            raise ValueError(f"every: must be >= 1, got {every}")
        self.encoder, self.publish_many = encoder, publish_many
        self.fleet_key = fleet_key
        self.pose_keys, self.state_keys, self.setpoint_keys = pose_keys, state_keys, setpoint_keys
        self.every = every
        self.count = 0
        self.published = 0  # snapshots published
        self._queue: queue.SimpleQueue[TickSnapshot | None] | None = None
        self._thread: threading.Thread | None = None
        if threaded:
            self._queue = queue.SimpleQueue()
            self._thread = threading.Thread(target=self._run, name="telemetry", daemon=True)
            self._thread.start()

    @property
    def backlog(self) -> int:
        return 0 if self._queue is None else self._queue.qsize()

    def submit(self, snap: TickSnapshot) -> None:
        if self._queue is None:
            self._publish(snap)
        else:
            self._queue.put(snap)

    def close(self, timeout: float = 5.0) -> None:
        """Publish whatever is queued, then stop the thread."""
        if self._queue is not None and self._thread is not None:
            self._queue.put(None)
            self._thread.join(timeout)
            self._queue = None

    def _run(self) -> None:
        q = self._queue
        assert q is not None
        while True:
            snap = q.get()
            if snap is None:
                return
            try:
                self._publish(snap)
            except Exception:  # a bad sink must not end the telemetry of the rest of the flight
                log.exception("telemetry of t=%.3f not published", snap.t)

    def _publish(self, s: TickSnapshot) -> None:
        enc = self.encoder
        t = round(float(s.t), 6)
        keys = [self.fleet_key]
        payloads = [enc.fleet(t, s.valid.tolist(), s.position, s.velocity, s.yaw, s.quaternion, s.pose_age, s.states,
                              s.onboard, s.battery_v, s.link_quality, s.connected, s.target, s.cross_track_error,
                              s.tasks, s.kinds, s.attitude, s.velocity_setpoint)]
        if self.count % self.every == 0:
            valid = s.valid.tolist()
            poses = enc.poses(t, s.position, s.velocity, s.yaw, s.quaternion, s.pose_age)
            states = enc.states(t, s.states, s.onboard, s.battery_v, s.link_quality, s.connected, s.target,
                                s.cross_track_error, s.tasks)
            setpoints = enc.setpoints(t, s.kinds, s.attitude, s.velocity_setpoint, np.zeros((len(valid), 3)))
            keys += [k for k, ok in zip(self.pose_keys, valid) if ok] + self.state_keys + self.setpoint_keys
            payloads += [p for p, ok in zip(poses, valid) if ok] + states + setpoints  # no pose before a mocap fix
        self.count += 1
        self.publish_many(keys, payloads)
        self.published += 1
