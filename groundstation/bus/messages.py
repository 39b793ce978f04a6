"""Bus message schemas: versioned dataclasses, encoded as JSON, one JSON Schema per type.

Every message is a JSON object whose fields are the dataclass fields plus `"type"` (e.g.
`"gs.DronePose"`) and `"v"` (schema version). `encode(msg) -> bytes`, `decode(cls,
payload) -> msg` (raises `UserError` with a one-line reason for malformed, mistyped,
NaN or unknown content). `json_schema(cls)` gives the JSON Schema used for MCAP channels
and Foxglove. Units: SI (m, m/s, rad, rad/s, N, V, s).

Requests (`Command`, `EventRequest`) are checked whole before anything runs: at most
`MAX_REQUEST_BYTES` bytes (`decode(..., max_bytes=...)`), nesting at most `MAX_DEPTH`
arrays/objects deep (every message), every number finite (`1e999` is refused, not read
as infinity) and integers within +-2^53, booleans only where a boolean is documented,
and each known action's arguments named, typed and within their documented range
(`Command.validate`, `EventRequest.validate`; the table in README.md).
"""
from __future__ import annotations

import dataclasses
import json
import math
import re
import types
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal, Union, get_args, get_origin, get_type_hints

import orjson

from groundstation.core import schema
from groundstation.core.errors import UserError

SCHEMA_VERSION = 1
MAX_REQUEST_BYTES = 65536  # a bus request (command, event); real ones are < 1 kB
MAX_DEPTH = 16  # nested arrays / objects in any message (the deepest message, Path, needs 3)
MAX_INT = 2**53  # integers beyond this lose precision as JSON numbers elsewhere
MAX_NAME = 64  # characters of an action, a drone name or a fault kind in a request
MAX_HEIGHT = 10.0  # m: no arena is higher (the fleet checks heights against its own ceiling)
MAX_SERVICE_TIME = 3600.0  # s an event may keep its UAVs (dispatch.events enforces the same)
MAX_EVENT_M = 64  # UAVs one event may ask for (the fleet checks its own size)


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
class FleetTelemetry:
    """`<prefix>/fleet/telemetry`: every drone's pose, state and setpoint of one tick, as arrays
    (row i is drone `names[i]`), for consumers that want the whole fleet in one message. The
    fields mean what DronePose, DroneState and Setpoint's fields of the same names mean;
    `valid` is False where the estimator has no pose (position then last known or 0)."""

    t: float
    names: list[str]
    valid: list[bool]
    position: list[list[float]]  # m, (n, 3)
    velocity: list[list[float]]  # m/s, (n, 3)
    yaw: list[float]  # rad
    quaternion: list[list[float]]  # (n, 4) x, y, z, w
    pose_age: list[float]  # s
    state: list[str]
    onboard_state: list[str]
    battery_v: list[float]
    link_quality: list[float]
    connected: list[bool]
    target: list[list[float]]  # m, (n, 3)
    cross_track_error: list[float]  # m
    task: list[str]
    setpoint_kind: list[str]  # none | stop | attitude | velocity
    attitude: list[list[float]]  # (n, 4): roll, pitch (rad), yaw rate (rad/s), thrust (N); 0 unless attitude
    velocity_setpoint: list[list[float]]  # m/s, (n, 3); 0 unless velocity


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

    action: takeoff | land | goto | estop | hover | reset | release | gains | fault | group | recording.
    `position` for goto (m), `gains` for gains, `args` for anything else (strings/numbers).
    `validate()` checks the arguments of every action in `COMMAND_ARGS` (names, types,
    ranges); other actions are left to the station, which refuses the ones it does not know.
    """

    action: str
    position: list[float] = field(default_factory=list)
    yaw: float = 0.0
    gains: dict[str, float] = field(default_factory=dict)
    args: dict[str, Any] = field(default_factory=dict)

    def validate(self) -> None:
        if not _ACTION.match(self.action):
            raise ValueError(f"action: {brief(self.action)} is not a command name (letters, digits, _; "
                             f"at most {MAX_NAME})")
        if not abs(self.yaw) <= 2 * math.pi:
            raise ValueError(f"yaw: must be within -2 pi..2 pi rad, got {number(self.yaw)}")
        spec = COMMAND_ARGS.get(self.action)
        if spec is None:
            return
        if self.position and self.action != "goto":
            raise ValueError(f"position: {self.action} takes no position (only goto does)")
        if self.action == "goto" and len(self.position) != 3:
            raise ValueError(f"position: goto needs 3 numbers [x, y, z] in metres, got {len(self.position)}")
        if self.gains and self.action != "gains":
            raise ValueError(f"gains: {self.action} takes no gains (only the gains action does)")
        if self.action == "gains" and not self.gains:
            raise ValueError("gains: the gains action needs at least one gain, e.g. {\"pos_kp_xy\": 2.0}")
        for name in self.gains:
            if not _ACTION.match(name):
                raise ValueError(f"gains: {brief(name)} is not a gain name")
        check_args(self.action, self.args, spec)


@dataclass(frozen=True)
class ArgSpec:
    """One argument of a bus command: its JSON type and, for numbers, the documented range."""

    kind: Literal["number", "integer", "boolean", "string", "vector3"]
    lo: float = -math.inf
    hi: float = math.inf
    unit: str = ""
    required: bool = False

    def describe(self) -> str:
        rng = "" if math.isinf(self.lo) and math.isinf(self.hi) else f" {number(self.lo)}..{number(self.hi)}"
        return f"{self.kind}{rng}{' ' + self.unit if self.unit else ''}"


# every documented argument of the station's commands (README.md, "Bus command arguments")
COMMAND_ARGS: dict[str, dict[str, ArgSpec]] = {
    "takeoff": {"height": ArgSpec("number", 0.1, MAX_HEIGHT, "m")},
    "land": {}, "hover": {}, "estop": {}, "reset": {}, "release": {}, "goto": {}, "gains": {},
    "group": {"enabled": ArgSpec("boolean")},
    "recording": {"on": ArgSpec("boolean")},
    "fault": {"drone": ArgSpec("string", required=True), "kind": ArgSpec("string", required=True),
              "duration": ArgSpec("number", 0.0, 3600.0, "s"), "magnitude": ArgSpec("number", -30.0, 30.0),
              "motor": ArgSpec("integer", 1, 4), "direction": ArgSpec("vector3", -1e3, 1e3),
              "delay": ArgSpec("number", 0.0, 3600.0, "s")},
}


def check_args(action: str, args: dict[str, Any], spec: dict[str, ArgSpec]) -> None:
    """Raise ValueError ("args.<name>: ...") unless `args` holds only the arguments of `spec`,
    each of its JSON type (booleans are booleans, numbers are not booleans) and in range."""
    for name in args:
        if name not in spec:
            allowed = ", ".join(spec) or "none"
            raise ValueError(f"args.{_key(name)}: {action} takes no such argument (allowed: {allowed})")
    for name, a in spec.items():
        if name not in args:
            if a.required:
                raise ValueError(f"args.{name}: {action} needs it ({a.describe()})")
            continue
        v = args[name]
        if a.kind == "boolean":
            if not isinstance(v, bool):
                raise ValueError(f"args.{name}: expected true or false, got {brief(v)}")
        elif a.kind == "string":
            if not isinstance(v, str) or not 0 < len(v) <= MAX_NAME:
                raise ValueError(f"args.{name}: expected a name (a string of 1..{MAX_NAME} characters), got {brief(v)}")
        elif a.kind == "vector3":
            if not (isinstance(v, list) and len(v) == 3 and all(_is_number(x) for x in v)):
                raise ValueError(f"args.{name}: expected 3 numbers [x, y, z], got {brief(v)}")
            if not all(a.lo <= x <= a.hi for x in v):
                raise ValueError(f"args.{name}: each component must be within {number(a.lo)}..{number(a.hi)}, got {brief(v)}")
        else:
            integer = a.kind == "integer"
            if not (isinstance(v, int) if integer else _is_number(v)) or isinstance(v, bool):
                raise ValueError(f"args.{name}: expected {'an integer' if integer else 'a number'}"
                                 f"{' (' + a.unit + ')' if a.unit else ''}, got {brief(v)}")
            if not a.lo <= v <= a.hi:
                raise ValueError(f"args.{name}: must be within {number(a.lo)}..{number(a.hi)}"
                                 f"{' ' + a.unit if a.unit else ''}, got {number(v)}")


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def number(v: Any) -> str:
    """A number for a message: plain Python formatting (never `np.float64(2.0)`)."""
    try:
        return f"{float(v):g}"
    except (TypeError, ValueError, OverflowError):
        return brief(v)


def brief(v: Any, n: int = 40) -> str:
    """repr of an outside value for a one-line message, cut to `n` characters."""
    return _cut(repr(v.tolist() if hasattr(v, "tolist") else v), n)


def _cut(text: str, n: int) -> str:
    return text if len(text) <= n else text[: n - 3] + "..."


def _key(name: str) -> str:
    """A key from outside as it goes into a message: as is when it is a plain name, else its repr."""
    return name if re.match(r"^[A-Za-z0-9_.-]{1,40}$", name) else brief(name)


_ACTION = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,%d}$" % (MAX_NAME - 1))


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

    def validate(self) -> None:
        if len(self.position) not in (2, 3):
            raise ValueError(f"position: expected 2 or 3 numbers [x, y(, z)] in metres, got {len(self.position)}")
        if not 1 <= self.m <= MAX_EVENT_M:
            raise ValueError(f"m: must be within 1..{MAX_EVENT_M} UAVs (and at most the fleet's size), got {self.m}")
        if not 0 <= self.service <= MAX_SERVICE_TIME:
            raise ValueError(f"service: must be within 0..{MAX_SERVICE_TIME:g} s, got {number(self.service)}")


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
    tick_p99_ms: float = 0.0  # of the last minute's ticks (6000 at 100 Hz)
    missed_deadlines: int = 0


@dataclass(frozen=True)
class Alert:
    """`<prefix>/alerts`: failsafes, crashes, link loss, watchdog: anything an operator must see."""

    t: float
    drone: str
    kind: str
    text: str
    severity: Literal["info", "warning", "critical"] = "warning"


@dataclass(frozen=True)
class RefusedRequest:
    """A request that could not be read (not JSON, too large or deep, a number out of range, a
    bad argument): recorded on its key in its place, so the recording keeps what was asked."""

    payload: str  # the request as received, its first 1024 characters (bytes that are not UTF-8 replaced)
    size: int  # bytes received
    reason: str  # why it was refused (the reply's message)

    @classmethod
    def of(cls, payload: bytes, reason: str) -> "RefusedRequest":
        return cls(payload=payload[:1024].decode("utf-8", "replace"), size=len(payload), reason=reason)


def type_name(cls: type) -> str:
    """The wire name of a message class: `gs.<WIRE_NAME or class name>` (fixed by the schema, not the code)."""
    return f"gs.{getattr(cls, 'WIRE_NAME', cls.__name__)}"


MESSAGE_TYPES: dict[str, type] = {
    type_name(cls): cls
    for cls in (DronePose, DroneState, Setpoint, FleetTelemetry, Path, Command,
                Reply, EventRequest, EventStatus, Coverage, ClockStatus, Alert,
                RefusedRequest)
}


def encode(msg: Any) -> bytes:
    """Message -> compact JSON bytes with its type and version."""
    d = {"type": type_name(type(msg)), "v": SCHEMA_VERSION}
    d.update(_plain(msg))
    return json.dumps(d, separators=(",", ":"), allow_nan=False).encode()


def encode_alerts(alerts: list[Alert]) -> list[bytes]:
    """`encode` of each alert in one pass with orjson (~1 us an alert instead of ~10: the
    simulator's 100 thrust unlocks of a fleet's take-off come in one tick). The same JSON (orjson
    writes non-ASCII text as UTF-8, not \\u escapes, and 1e-05 as 0.00001)."""
    head = {"type": type_name(Alert), "v": SCHEMA_VERSION}
    out = []
    for a in alerts:
        if not math.isfinite(a.t):
            out.append(encode(a))  # refused there, as for any message
            continue
        out.append(orjson.dumps({**head, "t": a.t, "drone": a.drone, "kind": a.kind, "text": a.text,
                                 "severity": a.severity}))
    return out


def _plain(msg: Any) -> dict:
    # dataclasses.asdict deep-copies; a shallow walk is enough for these flat messages
    out = {}
    for f in dataclasses.fields(msg):
        v = getattr(msg, f.name)
        if hasattr(v, "tolist"):
            v = v.tolist()
        out[f.name] = v
    return out


def decode(cls: type, payload: bytes | str, where: str = "message", max_bytes: int | None = None) -> Any:
    """JSON bytes -> message of type `cls`; any problem raises UserError naming it. `max_bytes`
    (requests from the bus: `MAX_REQUEST_BYTES`) refuses larger payloads before parsing."""
    if max_bytes is not None and len(payload) > max_bytes:
        raise UserError(f"{where}: request of {len(payload)} bytes is larger than the limit of {max_bytes} bytes")
    try:
        data = json.loads(payload, parse_constant=_reject_constant, parse_float=_finite_float, parse_int=_bounded_int)
    except _OutOfRange as exc:
        raise UserError(f"{where}: {exc}") from None
    except RecursionError:
        raise UserError(f"{where}: nested more than {MAX_DEPTH} arrays/objects deep") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise UserError(f"{where}: not valid JSON ({_cut(str(exc), 120)})") from None
    if _too_deep(data, payload):
        raise UserError(f"{where}: nested more than {MAX_DEPTH} arrays/objects deep")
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


class _OutOfRange(ValueError):
    """A JSON number no field can hold (overflows a double, or an integer beyond 2^53)."""


def _finite_float(text: str) -> float:
    v = float(text)
    if not math.isfinite(v):
        raise _OutOfRange(f"number {_cut(text, 24)} is out of range (finite numbers only)")
    return v


def _bounded_int(text: str) -> int:
    if len(text.lstrip("-")) > 16:
        raise _OutOfRange(f"integer {_cut(text, 24)} is out of range (+-2^53)")
    v = int(text)
    if abs(v) > MAX_INT:
        raise _OutOfRange(f"integer {text} is out of range (+-2^53)")
    return v


def _too_deep(data: Any, payload: bytes | str) -> bool:
    """True when `data` nests more than MAX_DEPTH arrays/objects (walked only when the payload
    has that many brackets at all, so flat messages cost one count)."""
    opens = payload.count(b"[") + payload.count(b"{") if isinstance(payload, bytes) else \
        payload.count("[") + payload.count("{")
    if opens <= MAX_DEPTH:
        return False
    level = [data]
    for _ in range(MAX_DEPTH):
        level = [c for v in level for c in (v.values() if isinstance(v, dict) else v if isinstance(v, list) else ())
                 if isinstance(c, (dict, list))]
        if not level:
            return False
    return True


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
