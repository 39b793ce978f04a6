"""The fleet loop's per-tick messages (DronePose, DroneState, Setpoint of every drone) as JSON.

Same JSON as `messages.encode` of the dataclasses, built for 50 drones at 100 Hz: the
fleet's arrays are cleaned in one numpy pass (`clean`: finite, rounded) and each message is
one plain dict serialised by orjson (Python's own float formatting alone costs ~0.7 us per
number, ~1 ms for a 50-drone tick; orjson's is ~20x faster) — no dataclass, no validation.
"""
from __future__ import annotations

import numpy as np
import orjson

from groundstation.bus import messages as msg  # Setpoint kinds the loop publishes, by code (`kinds` argument of `setpoints`)

SETPOINT_KINDS = ("none", "stop", "attitude", "velocity", "position")


def clean(a, decimals: int = 4, big: float = 1e6) -> list:
    """Array -> nested Python lists of finite floats rounded to `decimals` (NaN -> 0, inf -> +-big)."""
    x = np.clip(np.asarray(a, dtype=float), -big, big)
    x[np.isnan(x)] = 0.0
    return np.round(x, decimals).tolist()


class TickEncoder:
    """Encodes a fixed fleet's per-tick messages; every method returns one bytes per drone."""

    def __init__(self, names: list[str], uris: list[str], bodies: list[str]) -> None:
        self.names, self.uris, self.bodies = list(names), list(uris), list(bodies)
        self._pose, self._state, self._sp, self._fleet = (msg.type_name(c) for c in (
            msg.DronePose, msg.DroneState, msg.Setpoint, msg.FleetTelemetry))
        self._v = msg.SCHEMA_VERSION

    def poses(self, t: float, position, velocity, yaw, quaternion, pose_age) -> list[bytes]:
        """Arrays (n,3) (n,3) (n,) (n,4) (n,): one DronePose per drone (m, m/s, rad, s)."""
        rows = clean(np.column_stack([position, velocity, yaw, quaternion, pose_age]), 5)
        tp, v, dumps = self._pose, self._v, orjson.dumps
        return [dumps({"type": tp, "v": v, "t": t, "name": n, "position": r[0:3], "velocity": r[3:6], "yaw": r[6],
                       "quaternion": r[7:11], "pose_age": r[11]}) for n, r in zip(self.names, rows)]

    def states(self, t: float, states: list[str], onboard: list[str], battery_v, link_quality, connected: list[bool],
               target, cross_track_error, tasks: list[str]) -> list[bytes]:
        """One DroneState per drone: station state, telemetry (V, 0..1), target (m), error (m), task."""
        num = clean(np.column_stack([np.round(np.nan_to_num(np.asarray(battery_v, dtype=float)), 3),
                                     np.round(np.nan_to_num(np.asarray(link_quality, dtype=float)), 3),
                                     target, cross_track_error]), 5)
        tp, v, dumps = self._state, self._v, orjson.dumps
        return [dumps({"type": tp, "v": v, "t": t, "name": n, "state": s, "onboard_state": o, "battery_v": r[0],
                       "link_quality": r[1], "connected": bool(c), "target": r[2:5], "cross_track_error": r[5],
                       "uri": u, "mocap_body": b, "task": task})
                for n, u, b, s, o, c, r, task in zip(self.names, self.uris, self.bodies, states, onboard, connected,
                                                     num, tasks)]

    def setpoints(self, t: float, kinds: np.ndarray, attitude, velocity, position) -> list[bytes]:
        """One Setpoint per drone: `kinds` (n,) codes into SETPOINT_KINDS; attitude (n,4) roll, pitch (rad),
        yaw rate (rad/s), thrust (N); velocity (n,3) m/s; position (n,3) m. Fields a kind does not use
        must be zero (the caller masks them)."""
        rows = clean(np.column_stack([attitude, velocity, position]), 5)
        tp, v, dumps, ks = self._sp, self._v, orjson.dumps, SETPOINT_KINDS
        return [dumps({"type": tp, "v": v, "t": t, "name": n, "kind": ks[k], "roll": r[0], "pitch": r[1],
                       "yaw_rate": r[2], "thrust": r[3], "velocity": r[4:7], "position": r[7:10]})
                for n, k, r in zip(self.names, kinds.tolist(), rows)]

    def fleet(self, t: float, valid: list[bool], position, velocity, yaw, quaternion, pose_age, states: list[str],
              onboard: list[str], battery_v, link_quality, connected: list[bool], target, cross_track_error,
              tasks: list[str], kinds: np.ndarray, attitude, velocity_setpoint) -> bytes:
        """One FleetTelemetry of the whole fleet (same units and rounding as the per-drone messages;
        every number cleaned in one numpy pass)."""
        rows = clean(np.column_stack([position, velocity, yaw, quaternion, pose_age,
                                      np.round(np.nan_to_num(np.asarray(battery_v, dtype=float)), 3),
                                      np.round(np.nan_to_num(np.asarray(link_quality, dtype=float)), 3),
                                      target, cross_track_error, attitude, velocity_setpoint]), 5)
        ks = SETPOINT_KINDS
        return orjson.dumps({
            "type": self._fleet, "v": self._v, "t": t, "names": self.names, "valid": [bool(v) for v in valid],
            "position": [r[0:3] for r in rows], "velocity": [r[3:6] for r in rows], "yaw": [r[6] for r in rows],
            "quaternion": [r[7:11] for r in rows], "pose_age": [r[11] for r in rows], "state": states,
            "onboard_state": onboard, "battery_v": [r[12] for r in rows], "link_quality": [r[13] for r in rows],
            "connected": [bool(c) for c in connected], "target": [r[14:17] for r in rows],
            "cross_track_error": [r[17] for r in rows], "task": tasks, "setpoint_kind": [ks[k] for k in kinds.tolist()],
            "attitude": [r[18:22] for r in rows], "velocity_setpoint": [r[22:25] for r in rows]})
