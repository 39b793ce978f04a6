"""The tick's telemetry: a snapshot of the fleet's arrays, encoded and published.

The loop only copies what a tick produced into a `TickSnapshot` right after the setpoints
left. `TelemetryPublisher` encodes a snapshot (`TickEncoder.tick`: every message of the tick
from one numpy pass and one orjson call per field) and hands the messages to a sink (the
station's outbox: bus and recording). In a lockstep simulation it runs inline, in order
(deterministic); a station paced by the wall clock sends the snapshots as bytes (`to_bytes`,
~20 us for 50 drones) to its telemetry process (app/telemetry_process.py), which runs the same
publisher on its own interpreter: no GIL and no lost time slice there can delay a setpoint.

Per tick: one `FleetTelemetry` (every drone, as arrays) on `<prefix>/fleet/telemetry`, and
the per-drone DronePose / DroneState / Setpoint on their own keys every `every`-th tick
(`[station] drone_telemetry_rate`; every tick by default). A drone without a pose fix gets
no DronePose.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import orjson

from groundstation.bus.tick_encoder import FIELDS, TickEncoder
from groundstation.loop.statemachine import State

PublishMany = Callable[[list[str], list[bytes]], None]
STATE_VALUES = [s.value for s in State]  # by State code (statemachine.CODES)
# the float columns of a snapshot's wire form, in order, with their widths
FLOATS = (("position", 3), ("velocity", 3), ("yaw", 1), ("quaternion", 4), ("pose_age", 1), ("battery_v", 1),
          ("link_quality", 1), ("target", 3), ("cross_track_error", 1), ("attitude", 4), ("velocity_setpoint", 3))
WIDTH = sum(w for _, w in FLOATS)
# the wire form's float block is the encoder's block of numbers (`TickEncoder.tick(block=...)`)
assert [(name, w) for name, _, w in FIELDS] == list(FLOATS)
_HEAD = struct.Struct("<dII")  # t, n drones, length of the strings part


@dataclass(frozen=True)
class TickSnapshot:
    """What one tick produced (copies: the loop goes on changing its arrays). SI units."""

    t: float
    valid: np.ndarray  # (n,) bool: the estimate has a pose fix
    position: np.ndarray  # (n, 3) m
    velocity: np.ndarray  # (n, 3) m/s
    yaw: np.ndarray  # (n,) rad
    quaternion: np.ndarray  # (n, 4) x y z w
    pose_age: np.ndarray  # (n,) s
    states: np.ndarray  # (n,) State codes (statemachine.CODES)
    onboard: list[str]
    battery_v: np.ndarray  # (n,) V
    link_quality: np.ndarray  # (n,) 0..1
    connected: np.ndarray  # (n,) bool
    target: np.ndarray  # (n, 3) m
    cross_track_error: np.ndarray  # (n,) m
    tasks: list[str]
    kinds: np.ndarray  # (n,) setpoint kind codes (tick_encoder.SETPOINT_KINDS)
    attitude: np.ndarray  # (n, 4) roll, pitch (rad), yaw rate (rad/s), thrust (N); 0 unless attitude
    velocity_setpoint: np.ndarray  # (n, 3) m/s; 0 unless velocity
    # (n, WIDTH): the float columns as one block, when the snapshot came from its wire form (the
    # columns above are views of it); the encoder takes it as is
    floats: np.ndarray | None = field(default=None, repr=False, compare=False)

    def to_bytes(self) -> bytes:
        """Wire form: header, the float columns as one float64 block, four uint8 columns, the strings."""
        floats = np.column_stack([getattr(self, name) for name, _ in FLOATS]).astype("<f8", copy=False)
        codes = np.column_stack([self.valid, self.states, self.kinds, self.connected]).astype(np.uint8)
        text = orjson.dumps(self.onboard + self.tasks)
        return b"".join((_HEAD.pack(self.t, len(self.valid), len(text)), floats.tobytes(), codes.tobytes(), text))

    @classmethod
    def from_bytes(cls, data: bytes | memoryview) -> "TickSnapshot":
        t, n, ntext = _HEAD.unpack_from(data)
        at = _HEAD.size
        floats = np.frombuffer(data, "<f8", n * WIDTH, at).reshape(n, WIDTH)
        at += floats.nbytes
        codes = np.frombuffer(data, np.uint8, n * 4, at).reshape(n, 4)
        text = orjson.loads(bytes(data[at + codes.nbytes: at + codes.nbytes + ntext]))
        cols, k = {}, 0
        for name, w in FLOATS:
            cols[name] = floats[:, k] if w == 1 else floats[:, k:k + w]
            k += w
        return cls(t=t, valid=codes[:, 0].astype(bool), states=codes[:, 1].astype(np.int8), kinds=codes[:, 2].astype(np.int8),
                   connected=codes[:, 3].astype(bool), onboard=text[:n], tasks=text[n:], floats=floats, **cols)


class TelemetryPublisher:
    """Encodes snapshots and hands them to `publish_many(keys, payloads)`, in order."""

    def __init__(self, encoder: TickEncoder, publish_many: PublishMany, fleet_key: str, pose_keys: list[str],
                 state_keys: list[str], setpoint_keys: list[str], every: int = 1) -> None:
        if every < 1:
            raise ValueError(f"every: must be >= 1, got {every}")
        self.encoder, self.publish_many = encoder, publish_many
        self.fleet_key = fleet_key
        self.pose_keys, self.state_keys, self.setpoint_keys = pose_keys, state_keys, setpoint_keys
        self.every = every
        self._fleet_keys = [fleet_key]
        self._all_keys = [fleet_key, *pose_keys, *state_keys, *setpoint_keys]  # a tick where every drone has a fix
        self.count = 0
        self.published = 0  # snapshots published
        self.messages = 0  # messages published (fleet and per drone)

    def submit(self, s: TickSnapshot) -> None:
        """Encode and hand on one snapshot. The key lists handed to `publish_many` are reused from
        tick to tick (a sink must not change them); the payload list is new each time."""
        t = round(float(s.t), 6)
        states = [STATE_VALUES[c] for c in s.states.tolist()]
        per_drone = self.count % self.every == 0
        fleet, poses, state_msgs, setpoints = self.encoder.tick(
            t, s.valid, s.position, s.velocity, s.yaw, s.quaternion, s.pose_age, states, s.onboard, s.battery_v,
            s.link_quality, s.connected, s.target, s.cross_track_error, s.tasks, s.kinds, s.attitude,
            s.velocity_setpoint, per_drone=per_drone, block=s.floats)
        if not per_drone:
            keys, payloads = self._fleet_keys, [fleet]
        elif s.valid.all():
            keys, payloads = self._all_keys, [fleet, *poses, *state_msgs, *setpoints]
        else:  # no pose before a mocap fix
            valid = s.valid.tolist()
            keys = [self.fleet_key, *[k for k, ok in zip(self.pose_keys, valid) if ok], *self.state_keys,
                    *self.setpoint_keys]
            payloads = [fleet, *[p for p, ok in zip(poses, valid) if ok], *state_msgs, *setpoints]
        self.count += 1
        self.publish_many(keys, payloads)
        self.published += 1
        self.messages += len(keys)

    def close(self, timeout: float = 5.0) -> None:
        """Nothing waits here (inline: every snapshot is published when submitted)."""
