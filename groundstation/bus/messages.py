"""Bus message schemas: versioned dataclasses, encoded as JSON, one JSON Schema per type.

Every message is a JSON object whose fields are the dataclass fields plus `"type"` (e.g.
`"gs.DronePose"`) and `"v"` (schema version). `encode(msg) -> bytes`, `decode(cls,
payload) -> msg` (raises `UserError` with a one-line reason for malformed, mistyped,
NaN or unknown content). `json_schema(cls)` gives the JSON Schema used for MCAP channels
and Foxglove. Units: SI (m, m/s, rad, rad/s, N, V, s).
"""
from __future__ import annotations

import dataclasses
import json
import math
import types
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal, Union, get_args, get_origin, get_type_hints

from groundstation.core import schema
from groundstation.core.errors import UserError

SCHEMA_VERSION = 1


@dataclass(frozen=True)
class DronePose:
    """`<prefix>/drone/<name>/pose`: estimated pose at time t (s)."""

    t: float
    name: str
    position: list[float]  # m, world frame
    velocity: list[float]  # m/s
    yaw: float  # rad, CCW from +x
    quaternion: list[float]  # x, y, z, w (from mocap)
    pose_age: float = 0.0  # s since the last mocap pose


@dataclass(frozen=True)
class DroneState:
    """`<prefix>/drone/<name>/state`: the station's state machine and the drone's telemetry."""

    t: float
    name: str
    state: str  # disconnected | idle | taking_off | hovering | flying | landing | emergency | lost
    onboard_state: str
    battery_v: float
    link_quality: float
    connected: bool
    target: list[float]  # m, the hold point or path end
    cross_track_error: float = 0.0  # m
    uri: str = ""
    mocap_body: str = ""
    task: str = ""  # what the group system has it doing (e.g. "event 3", "coverage")


@dataclass(frozen=True)
class Setpoint:
    """`<prefix>/drone/<name>/setpoint`: what was sent to the drone this tick."""

    t: float
    name: str
    kind: Literal["attitude", "velocity", "position", "stop", "none"]
    roll: float = 0.0  # rad
    pitch: float = 0.0  # rad
    yaw_rate: float = 0.0  # rad/s
    thrust: float = 0.0  # N
    velocity: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # m/s (velocity kind)
    position: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # m (position kind)


@dataclass(frozen=True)
class Path:
    """`<prefix>/drone/<name>/path`: the path the drone is flying (empty waypoints: none)."""

    t: float
    name: str
    waypoints: list[list[float]]  # m, (k, 3)
    speeds: list[float]  # m/s per segment (k-1)
    purpose: str = ""


@dataclass(frozen=True)
class Command:
    """Request to a `.../cmd` queryable.

    action: takeoff | land | goto | estop | hover | gains | fault | group | recording | event.
    `position` for goto (m), `gains` for gains, `args` for anything else (strings/numbers).
    """

    action: str
    position: list[float] = field(default_factory=list)
    yaw: float = 0.0
    gains: dict[str, float] = field(default_factory=dict)
    args: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Reply:
    """Reply of every queryable: ok, a human-readable message, optional data."""

    ok: bool
    message: str
    data: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class EventRequest:
    """Request to `<prefix>/events/new`: an event at `position` needing `m` UAVs for `service` s."""

    position: list[float]
    m: int = 1
    service: float = 5.0


@dataclass(frozen=True)
class EventStatus:
    """`<prefix>/events/<id>`: published at every change of an event."""

    t: float
    id: str
    position: list[float]
    m: int
    service: float
    arrival: float
    status: str  # queued | assigned | in_service | done | failed
    uavs: list[str] = field(default_factory=list)
    reason: str = ""
    waiting_time: float = -1.0  # s from arrival to the m-th UAV's arrival, -1 until known


@dataclass(frozen=True)
class Coverage:
    """`<prefix>/group/coverage`: the current target configuration of the free UAVs."""

    t: float
    uavs: list[str]
    positions: list[list[float]]
    cost: float
    enabled: bool = True


@dataclass(frozen=True)
class ClockStatus:
    """`<prefix>/clock`: station time (s) once per second, and the tick statistics."""

    WIRE_NAME: ClassVar[str] = "Clock"

    t: float
    tick_p99_ms: float = 0.0
    missed_deadlines: int = 0


@dataclass(frozen=True)
class Alert:
    """`<prefix>/alerts`: failsafes, crashes, link loss, watchdog: anything an operator must see."""

    t: float
    drone: str
    kind: str
    text: str
    severity: Literal["info", "warning", "critical"] = "warning"


def type_name(cls: type) -> str:
    """The wire name of a message class: `gs.<WIRE_NAME or class name>` (fixed by the schema, not the code)."""
    return f"gs.{getattr(cls, 'WIRE_NAME', cls.__name__)}"


MESSAGE_TYPES: dict[str, type] = {
    type_name(cls): cls
    for cls in (DronePose, DroneState, Setpoint, Path, Command, Reply, EventRequest, EventStatus, Coverage, ClockStatus, Alert)
}


def encode(msg: Any) -> bytes:
    """Message -> compact JSON bytes with its type and version."""
    d = {"type": type_name(type(msg)), "v": SCHEMA_VERSION}
    d.update(_plain(msg))
    return json.dumps(d, separators=(",", ":"), allow_nan=False).encode()


def _plain(msg: Any) -> dict:
    # dataclasses.asdict deep-copies; a shallow walk is enough for these flat messages
    out = {}
    for f in dataclasses.fields(msg):
        v = getattr(msg, f.name)
        if hasattr(v, "tolist"):
            v = v.tolist()
        out[f.name] = v
    return out


def decode(cls: type, payload: bytes | str, where: str = "message") -> Any:
    """JSON bytes -> message of type `cls`; any problem raises UserError naming it."""
    try:
        data = json.loads(payload, parse_constant=_reject_constant)
    except (ValueError, UnicodeDecodeError) as exc:
        raise UserError(f"{where}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise UserError(f"{where}: expected a JSON object")
    data = dict(data)
    t = data.pop("type", type_name(cls))
    v = data.pop("v", SCHEMA_VERSION)
    if t != type_name(cls):
        raise UserError(f"{where}: type is {t!r}, expected {type_name(cls)!r}")
    if v != SCHEMA_VERSION:
        raise UserError(f"{where}: schema version {v!r} not supported (this station speaks {SCHEMA_VERSION})")
    return schema.load(cls, data, where)


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not allowed")


def json_schema(cls: type) -> dict:
    """JSON Schema (draft 2020-12) of a message type, generated from its type hints."""
    hints = get_type_hints(cls)
    props: dict[str, Any] = {"type": {"const": type_name(cls)}, "v": {"const": SCHEMA_VERSION}}
    required = []
    for f in dataclasses.fields(cls):
        props[f.name] = _json_type(hints[f.name])
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            required.append(f.name)
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": type_name(cls),
        "description": (cls.__doc__ or "").strip().splitlines()[0],
        "type": "object",
        "properties": props,
        "required": required,
        "additionalProperties": False,
    }


def _json_type(tp: Any) -> dict:
    origin = get_origin(tp)
    if tp is float:
        return {"type": "number"}
    if tp is int:
        return {"type": "integer"}
    if tp is bool:
        return {"type": "boolean"}
    if tp is str:
        return {"type": "string"}
    if tp is Any:
        return {}
    if origin is Literal:
        return {"enum": list(get_args(tp))}
    if origin is list:
        return {"type": "array", "items": _json_type(get_args(tp)[0])}
    if origin is dict:
        return {"type": "object", "additionalProperties": _json_type(get_args(tp)[1])}
    if origin in (Union, types.UnionType):
        return {"anyOf": [_json_type(a) for a in get_args(tp)]}
    raise TypeError(f"no JSON type for {tp!r}")


def finite(values: Any) -> bool:
    """True when every number in a flat list/array is finite (guards for bus input)."""
    try:
        return all(math.isfinite(float(v)) for v in values)
    except (TypeError, ValueError):
        return False
