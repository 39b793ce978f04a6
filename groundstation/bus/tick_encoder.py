"""The fleet loop's per-tick messages (DronePose, DroneState, Setpoint of every drone) as JSON.

Same JSON as `messages.encode` of the dataclasses, built for 50 drones at 100 Hz: the
fleet's arrays are cleaned in one numpy pass (`clean`: finite, rounded) and serialised by
orjson (Python's own float formatting alone costs ~0.7 us per number; orjson's is ~20x faster).

`tick` (the loop's path, every tick) makes no dict and no Python float per message: the
tick's numbers are cleaned as one block, orjson writes each field of it (all drones' positions,
...) in one call, which is that field's text in the fleet message and, split, each drone's; the
whole tick's messages (the fleet message, then every drone's pose, state and setpoint) are one
`b"".join` of a piece list built once at construction (names, URIs, keys and every other
constant part, slots for the tick's texts at fixed positions), filled by ~40 slice assignments
and split at the newlines that separate the messages (orjson never writes a raw newline).
The bytes are those of `fleet`, `poses`, `states`, `setpoints` (one plain dict and one orjson
call per message, the form `tick` replaced): tests/core/test_telemetry_encoding.py compares
`tick` with them and with a frozen copy of the old encoder, byte for byte.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import orjson

from groundstation.bus import messages as msg  # Setpoint kinds the loop publishes, by code (`kinds` argument of `setpoints`)

SETPOINT_KINDS = ("none", "stop", "attitude", "velocity", "position")
MAX_STRINGS = 4096  # distinct state / task strings whose JSON text `tick` keeps (more: it starts afresh)
_NUMPY = orjson.OPT_SERIALIZE_NUMPY  # float64 arrays: the same text orjson writes for Python floats (tested)
_BOOL = (b"false", b"true")
# the number fields of a tick, in FleetTelemetry's order: (name, first column of the cleaned block, width)
FIELDS = (("position", 0, 3), ("velocity", 3, 3), ("yaw", 6, 1), ("quaternion", 7, 4), ("pose_age", 11, 1),
          ("battery_v", 12, 1), ("link_quality", 13, 1), ("target", 14, 3), ("cross_track_error", 17, 1),
          ("attitude", 18, 4), ("velocity_setpoint", 22, 3))
_COLUMNS = 25
_TIME = "t"


def clean(a, decimals: int = 4, big: float = 1e6) -> list:
    """Array -> nested Python lists of finite floats rounded to `decimals` (NaN -> 0, inf -> +-big)."""
    x = np.clip(np.asarray(a, dtype=float), -big, big)
    x[np.isnan(x)] = 0.0
    return np.round(x, decimals).tolist()


def _text_list(texts: list[bytes]) -> bytes:
    """A JSON list of JSON texts (what orjson writes for the list of their values)."""
    return b"[" + b",".join(texts) + b"]"


class _Plan:
    """The pieces of one `b"".join`: constant text and slots. A slot takes its text from a source
    (a field of the fleet message, a drone's field, the time) within a group (one kind of message);
    a source's slots in a group lie at evenly spaced positions, so one slice assignment fills them."""

    def __init__(self) -> None:
        self.pieces: list[bytes] = []
        self._at: dict[tuple[str, int], list[int]] = {}
        self._joined = False  # the last piece is constant text (the next constant joins it)
        self.group = 0

    def text(self, b: bytes) -> None:
        if self._joined:
            self.pieces[-1] += b
        else:
            self.pieces.append(b)
            self._joined = True

    def key(self, name: str, first: bool = False) -> None:
        self.text((b"{" if first else b",") + orjson.dumps(name) + b":")

    def const(self, key: str, value: Any, first: bool = False) -> None:
        self.key(key, first)
        self.text(orjson.dumps(value))

    def slot(self, key: str, source: str, bracket: bool = False) -> None:
        """Field `key` from `source`; `bracket`: the source's text is a list's items, without the brackets."""
        self.key(key)
        if bracket:
            self.text(b"[")
        self._at.setdefault((source, self.group), []).append(len(self.pieces))
        self.pieces.append(b"")
        self._joined = False
        if bracket:
            self.text(b"]")

    def program(self) -> list[tuple[slice, str, int]]:
        """(positions, source, count) of every source in every group."""
        out = []
        for (source, _), at in self._at.items():
            step = at[1] - at[0] if len(at) > 1 else 1
            if any(b - a != step for a, b in zip(at, at[1:])):
                raise AssertionError(f"slots of {source} not evenly spaced")
            out.append((slice(at[0], at[-1] + 1, step), source, len(at)))
        return out


class TickEncoder:
    """Encodes a fixed fleet's per-tick messages; every per-drone method returns one bytes per drone."""

    def __init__(self, names: list[str], uris: list[str], bodies: list[str]) -> None:
        self.names, self.uris, self.bodies = list(names), list(uris), list(bodies)
        self._pose, self._state, self._sp, self._fleet = (msg.type_name(c) for c in (
            msg.DronePose, msg.DroneState, msg.Setpoint, msg.FleetTelemetry))
        self._v = msg.SCHEMA_VERSION
        self._kinds = [orjson.dumps(k) for k in SETPOINT_KINDS]
        self._strings: dict[str, bytes] = {}
        fleet_only, whole = _Plan(), _Plan()
        self._fleet_plan(fleet_only)
        self._fleet_plan(whole)
        self._drone_plans(whole)
        self._fleet_pieces, self._fleet_program = fleet_only.pieces, fleet_only.program()
        self._pieces, self._program = whole.pieces, whole.program()

    # ---- a whole tick (the loop's path) -------------------------------------------------------
    def tick(self, t: float, valid, position, velocity, yaw, quaternion, pose_age, states: list[str],
             onboard: list[str], battery_v, link_quality, connected, target, cross_track_error, tasks: list[str],
             kinds: np.ndarray, attitude, velocity_setpoint, per_drone: bool = True, block: np.ndarray | None = None
             ) -> tuple[bytes, list[bytes], list[bytes], list[bytes]]:
        """(fleet message, poses, states, setpoints): the bytes `fleet`, `poses`, `states` and
        `setpoints` (at a zero position) return for the same arguments, from one cleaning pass and
        one orjson call per field; the per-drone lists are empty unless `per_drone`. `block`: the
        same numbers as one (n, 25) array, columns in `FIELDS` order (a snapshot's wire form has it)."""
        n = len(self.names)
        if block is not None and block.shape == (n, _COLUMNS):
            rows = np.array(block, dtype=float)
        else:
            rows = np.empty((n, _COLUMNS))
            for (_, col, width), a in zip(FIELDS, (position, velocity, yaw, quaternion, pose_age, battery_v,
                                                   link_quality, target, cross_track_error, attitude,
                                                   velocity_setpoint)):
                rows[:, col:col + width] = np.reshape(a, (n, width))
        # battery and link quality: NaN -> 0 and rounded to 3 decimals before the 5 of every number
        # (np.nan_to_num's huge stand-in for inf, rounded, became inf: the same as rounding inf itself)
        rows[:, 12:14] = np.round(rows[:, 12:14].T, 3).T
        np.clip(rows, -1e6, 1e6, out=rows)
        rows[np.isnan(rows)] = 0.0
        np.round(rows, 5, out=rows)
        src: dict[str, list[bytes]] = {}
        drone = per_drone and n > 0
        for name, col, width in FIELDS:
            text = orjson.dumps(np.ascontiguousarray(rows[:, col] if width == 1 else rows[:, col:col + width]),
                                option=_NUMPY)
            src[name] = [text]
            if drone:  # each drone's numbers of the field, as in the field's list: "x,y,z" or "x"
                src["." + name] = text[2:-2].split(b"],[") if width > 1 else text[1:-1].split(b",")
        state_t, onboard_t, task_t = self._texts(states), self._texts(onboard), self._texts(tasks)
        kind_t = [self._kinds[k] for k in np.asarray(kinds).tolist()]
        connected_t = [_BOOL[c] for c in np.asarray(connected, dtype=bool).tolist()]
        src["valid"] = [orjson.dumps(np.asarray(valid, dtype=bool), option=_NUMPY)]
        src["connected"] = [_text_list(connected_t)]
        for name, texts in (("state", state_t), ("onboard_state", onboard_t), ("task", task_t),
                            ("setpoint_kind", kind_t)):
            src[name] = [_text_list(texts)]
        tb = orjson.dumps(t)
        if not drone:
            fleet = self._fill(self._fleet_pieces, self._fleet_program, tb, src)
            return fleet, [], [], []
        src.update({".state": state_t, ".onboard_state": onboard_t, ".task": task_t, ".kind": kind_t,
                    ".connected": connected_t})
        att = src["attitude"][0][2:-2].replace(b"],[", b",").split(b",")
        for k, name in enumerate((".roll", ".pitch", ".yaw_rate", ".thrust")):
            src[name] = att[k::4]
        parts = self._fill(self._pieces, self._program, tb, src).split(b"\n")
        if len(parts) != 1 + 3 * n:  # cannot happen (no orjson text holds a raw newline); the slow path if it did
            return (self.fleet(t, valid, position, velocity, yaw, quaternion, pose_age, states, onboard, battery_v,
                               link_quality, connected, target, cross_track_error, tasks, kinds, attitude,
                               velocity_setpoint),
                    self.poses(t, position, velocity, yaw, quaternion, pose_age),
                    self.states(t, states, onboard, battery_v, link_quality, connected, target, cross_track_error, tasks),
                    self.setpoints(t, kinds, attitude, velocity_setpoint, np.zeros((n, 3))))
        return parts[0], parts[1:n + 1], parts[n + 1:2 * n + 1], parts[2 * n + 1:]

    @staticmethod
    def _fill(pieces: list[bytes], program: list[tuple[slice, str, int]], tb: bytes,
              src: dict[str, list[bytes]]) -> bytes:
        for at, source, count in program:
            pieces[at] = [tb] * count if source == _TIME else src[source]
        return b"".join(pieces)

    def _texts(self, strings: list[str]) -> list[bytes]:
        """The JSON text of each string (cached: states, onboard states and tasks repeat tick after tick)."""
        cache = self._strings
        try:
            return [cache[s] for s in strings]
        except (KeyError, TypeError):
            pass
        if len(cache) > MAX_STRINGS:
            cache.clear()
        out = []
        for s in strings:
            b = orjson.dumps(s)
            if isinstance(s, str):  # a copy: orjson's bytes keep their 4 KB buffer (a soak's event tasks grew 16 MB)
                b = cache[s] = bytes(memoryview(b))
            out.append(b)
        return out

    def _fleet_plan(self, p: _Plan) -> None:
        p.const("type", self._fleet, first=True)
        p.const("v", self._v)
        p.slot("t", _TIME)
        p.const("names", self.names)
        p.slot("valid", "valid")
        for name, _, _ in FIELDS[:5]:
            p.slot(name, name)
        p.slot("state", "state")
        p.slot("onboard_state", "onboard_state")
        for name, _, _ in FIELDS[5:7]:
            p.slot(name, name)
        p.slot("connected", "connected")
        for name, _, _ in FIELDS[7:9]:
            p.slot(name, name)
        p.slot("task", "task")
        p.slot("setpoint_kind", "setpoint_kind")
        for name, _, _ in FIELDS[9:]:
            p.slot(name, name)
        p.text(b"}")

    def _drone_plans(self, p: _Plan) -> None:
        """After the fleet message: every drone's pose, then state, then setpoint, a newline before each."""

        def head(type_name: str, name: str) -> None:
            p.text(b"\n")
            p.const("type", type_name, first=True)
            p.const("v", self._v)
            p.slot("t", _TIME)
            p.const("name", name)

        p.group += 1
        for name in self.names:
            head(self._pose, name)
            for key in ("position", "velocity", "yaw", "quaternion", "pose_age"):
                p.slot(key, "." + key, bracket=key in ("position", "velocity", "quaternion"))
            p.text(b"}")
        p.group += 1
        for name, uri, body in zip(self.names, self.uris, self.bodies):
            head(self._state, name)
            p.slot("state", ".state")
            p.slot("onboard_state", ".onboard_state")
            p.slot("battery_v", ".battery_v")
            p.slot("link_quality", ".link_quality")
            p.slot("connected", ".connected")
            p.slot("target", ".target", bracket=True)
            p.slot("cross_track_error", ".cross_track_error")
            p.const("uri", uri)
            p.const("mocap_body", body)
            p.slot("task", ".task")
            p.text(b"}")
        p.group += 1
        for name in self.names:
            head(self._sp, name)
            p.slot("kind", ".kind")
            for key in ("roll", "pitch", "yaw_rate", "thrust"):
                p.slot(key, "." + key)
            p.slot("velocity", ".velocity_setpoint", bracket=True)
            p.const("position", [0.0, 0.0, 0.0])
            p.text(b"}")

    # ---- one kind at a time: a dict and an orjson call per message ----------------------------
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
                for n, k, r in zip(self.names, np.asarray(kinds).tolist(), rows)]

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
            "cross_track_error": [r[17] for r in rows], "task": tasks,
            "setpoint_kind": [ks[k] for k in np.asarray(kinds).tolist()],
            "attitude": [r[18:22] for r in rows], "velocity_setpoint": [r[22:25] for r in rows]})
