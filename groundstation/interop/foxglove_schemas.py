"""Our bus messages as Foxglove schema messages (JSON encoding, JSON Schema), for live view and MCAP.

`translate(key, payload, time_offset=0.0) -> [(topic, schema_name, schema, json_bytes)]`
is pure and cheap (one `json.loads` per message, cached schemas):

    gs.DronePose   -> /drones/<name>/pose  foxglove.PoseInFrame      and /tf foxglove.FrameTransform world -> <name>
    gs.DroneState  -> /drones/<name>/state gs.DroneState (unchanged: the Plot panel plots its fields;
                                         recordings hold it at the pose view's rate, the live view every message)
    gs.Path        -> /scene/paths         foxglove.SceneUpdate  entity path/<name> (line strip; empty = deleted)
    gs.EventStatus -> /scene/events        foxglove.SceneUpdate  entity event/<id> (cylinder coloured by status + label)
    gs.Coverage    -> /scene/coverage      foxglove.SceneUpdate  entity coverage (spheres at the targets)
    gs.Arena       -> /scene/arena         foxglove.SceneUpdate  entity arena (floor outline, obstacle boxes)
    gs.Regions     -> /scene/regions       foxglove.SceneUpdate  entities regions/z1, regions/z2 (one flat box per run of cells)
    gs.Alert       -> /alerts              foxglove.Log (level INFO, WARNING or ERROR from the severity, name
                                         "gs.<drone>" or "gs.fleet", message "<kind>: <text>"): the Log panel filters it

Times: station time t (s) + `time_offset` (s) -> {sec, nsec}. Frame: "world" (x, y floor, z up).
The schemas below are written from the Foxglove schema reference (field names and types
of each message); only JSON encoding is used.
"""
from __future__ import annotations

import json
import math
import zlib
from typing import Any, Literal

import numpy as np
import orjson

from groundstation.bus import messages

WORLD = "world"
Out = tuple[str, str, dict, bytes]

# ---- JSON Schemas of the Foxglove messages we emit -----------------------------------------------


def _o(title: str, props: dict[str, Any], required: list[str] | None = None) -> dict:
    return {"title": title, "type": "object", "properties": props, "required": list(props) if required is None else required}


_NUM, _STR, _BOOL = {"type": "number"}, {"type": "string"}, {"type": "boolean"}
_TIME = {"type": "object", "title": "time", "properties": {"sec": {"type": "integer", "minimum": 0},
                                                         "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_DURATION = {"type": "object", "title": "duration", "properties": {"sec": {"type": "integer"},
                                                                 "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_VEC3 = _o("foxglove.Vector3", {"x": _NUM, "y": _NUM, "z": _NUM})
_POINT3 = _o("foxglove.Point3", {"x": _NUM, "y": _NUM, "z": _NUM})
_QUAT = _o("foxglove.Quaternion", {"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM})
_COLOR = _o("foxglove.Color", {"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM})
_POSE = _o("foxglove.Pose", {"position": _VEC3, "orientation": _QUAT})
_ARR = lambda item: {"type": "array", "items": item}  # noqa: E731

POSE_IN_FRAME = _o("foxglove.PoseInFrame", {"timestamp": _TIME, "frame_id": _STR, "pose": _POSE})
FRAME_TRANSFORM = _o("foxglove.FrameTransform", {"timestamp": _TIME, "parent_frame_id": _STR, "child_frame_id": _STR,
                                                 "translation": _VEC3, "rotation": _QUAT})
_CUBE = _o("foxglove.CubePrimitive", {"pose": _POSE, "size": _VEC3, "color": _COLOR})
_SPHERE = _o("foxglove.SpherePrimitive", {"pose": _POSE, "size": _VEC3, "color": _COLOR})
_CYLINDER = _o("foxglove.CylinderPrimitive", {"pose": _POSE, "size": _VEC3, "bottom_scale": _NUM, "top_scale": _NUM,
                                              "color": _COLOR})
_ARROW = _o("foxglove.ArrowPrimitive", {"pose": _POSE, "shaft_length": _NUM, "shaft_diameter": _NUM,
                                        "head_length": _NUM, "head_diameter": _NUM, "color": _COLOR})
_LINE = _o("foxglove.LinePrimitive", {
    "type": {"title": "foxglove.LineType", "oneOf": [{"title": "LINE_STRIP", "const": 0}, {"title": "LINE_LOOP", "const": 1},
                                                    {"title": "LINE_LIST", "const": 2}]},
    "pose": _POSE, "thickness": _NUM, "scale_invariant": _BOOL, "points": _ARR(_POINT3), "color": _COLOR,
    "colors": _ARR(_COLOR), "indices": _ARR({"type": "integer", "minimum": 0})})
_TRIANGLES = _o("foxglove.TriangleListPrimitive", {"pose": _POSE, "points": _ARR(_POINT3), "color": _COLOR,
                                                   "colors": _ARR(_COLOR), "indices": _ARR({"type": "integer", "minimum": 0})})
_TEXT = _o("foxglove.TextPrimitive", {"pose": _POSE, "billboard": _BOOL, "font_size": _NUM, "scale_invariant": _BOOL,
                                      "color": _COLOR, "text": _STR})
_MODEL = _o("foxglove.ModelPrimitive", {"pose": _POSE, "scale": _VEC3, "color": _COLOR, "override_color": _BOOL,
                                        "url": _STR, "media_type": _STR, "data": {"type": "string", "contentEncoding": "base64"}})
_KV = _o("foxglove.KeyValuePair", {"key": _STR, "value": _STR})
_ENTITY = _o("foxglove.SceneEntity", {
    "timestamp": _TIME, "frame_id": _STR, "id": _STR, "lifetime": _DURATION, "frame_locked": _BOOL,
    "metadata": _ARR(_KV), "arrows": _ARR(_ARROW), "cubes": _ARR(_CUBE), "spheres": _ARR(_SPHERE),
    "cylinders": _ARR(_CYLINDER), "lines": _ARR(_LINE), "triangles": _ARR(_TRIANGLES), "texts": _ARR(_TEXT),
    "models": _ARR(_MODEL)})
_DELETION = _o("foxglove.SceneEntityDeletion", {
    "timestamp": _TIME, "type": {"title": "foxglove.SceneEntityDeletionType",
                                 "oneOf": [{"title": "MATCHING_ID", "const": 0}, {"title": "ALL", "const": 1}]},
    "id": _STR})
SCENE_UPDATE = _o("foxglove.SceneUpdate", {"deletions": _ARR(_DELETION), "entities": _ARR(_ENTITY)})
LOG_LEVELS = {"unknown": 0, "debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
LOG = _o("foxglove.Log", {
    "timestamp": _TIME,
    "level": {"title": "foxglove.LogLevel", "oneOf": [{"title": k.upper(), "const": v} for k, v in LOG_LEVELS.items()]},
    "message": _STR, "name": _STR, "file": _STR, "line": {"type": "integer", "minimum": 0}})
SEVERITY_LEVEL = {"info": LOG_LEVELS["info"], "warning": LOG_LEVELS["warning"], "critical": LOG_LEVELS["error"]}

SCHEMAS: dict[str, dict] = {s["title"]: s for s in (POSE_IN_FRAME, FRAME_TRANSFORM, SCENE_UPDATE, LOG)}
_RAW = {name: messages.json_schema(cls) for name, cls in messages.MESSAGE_TYPES.items()}

# ---- colours ---------------------------------------------------------------------------------
PALETTE = np.array([[30, 136, 229], [229, 57, 53], [67, 160, 71], [251, 140, 0], [142, 36, 170], [0, 172, 193],
                    [109, 76, 65], [57, 73, 171], [192, 202, 51], [216, 27, 96], [0, 137, 123], [94, 53, 177]]) / 255.0
EVENT_COLOURS = {"queued": (0.6, 0.6, 0.6), "assigned": (0.98, 0.55, 0.0), "in_service": (0.9, 0.22, 0.21),
                 "done": (0.26, 0.63, 0.28), "failed": (0.1, 0.1, 0.1)}


def colour_of(name: str, alpha: float = 1.0) -> dict:
    """A stable colour per drone name (same in every tool run)."""
    r, g, b = PALETTE[zlib.crc32(name.encode()) % len(PALETTE)]
    return {"r": float(r), "g": float(g), "b": float(b), "a": alpha}


# ---- helpers ---------------------------------------------------------------------------------
def stamp(t: float) -> dict:
    t = max(0.0, float(t))
    sec = int(math.floor(t))
    return {"sec": sec, "nsec": min(int(round((t - sec) * 1e9)), 999_999_999)}


_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def _pose(x: float, y: float, z: float, q: dict | None = None) -> dict:
    return {"position": {"x": float(x), "y": float(y), "z": float(z)}, "orientation": q or _IDENTITY}


def _xyz(p: list[float]) -> tuple[float, float, float]:
    return float(p[0]), float(p[1]), float(p[2]) if len(p) > 2 else 0.0


def _entity(ts: dict, eid: str, **prims: Any) -> dict:
    e = {"timestamp": ts, "frame_id": WORLD, "id": eid, "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False,
         "metadata": [], "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [], "triangles": [],
         "texts": [], "models": []}
    e.update(prims)
    return e


def _scene(topic: str, entities: list[dict], deletions: list[dict] | None = None) -> Out:
    return topic, SCENE_UPDATE["title"], SCENE_UPDATE, _dump({"deletions": deletions or [], "entities": entities})


def _dump(d: dict) -> bytes:
    return json.dumps(d, separators=(",", ":"), allow_nan=False).encode()


def _yaw_quat(yaw: float) -> dict:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


def _text(x: float, y: float, z: float, text: str, size: float = 14.0) -> dict:
    return {"pose": _pose(x, y, z), "billboard": True, "font_size": size, "scale_invariant": True,
            "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}, "text": text}


# ---- translation ---------------------------------------------------------------------------
def translate(key: str, payload: bytes, time_offset: float = 0.0) -> list[Out]:
    """One bus message -> the Foxglove messages showing it (empty for anything else)."""
    try:
        d = orjson.loads(payload)
    except orjson.JSONDecodeError:  # a ValueError: also bad UTF-8
        return []
    if not isinstance(d, dict):
        return []
    kind = d.get("type")
    fn = _TRANSLATORS.get(kind) if isinstance(kind, str) else None
    if fn is None:
        return []
    try:
        return fn(d, payload, time_offset)
    except (KeyError, TypeError, ValueError, IndexError):
        return []  # malformed message from the bus: nothing to draw


def view_schema(topic: str, payload: bytes) -> tuple[str, dict | None]:
    """(schema name, JSON schema) of a Foxglove view message already in a recording (`translate`'s
    topics), so a copy keeps its schema; ("", None) for a topic that is none of them."""
    if topic == "/tf":
        return FRAME_TRANSFORM["title"], FRAME_TRANSFORM
    if topic.startswith("/scene/"):
        return SCENE_UPDATE["title"], SCENE_UPDATE
    if topic.startswith("/drones/") and topic.endswith("/pose"):
        return POSE_IN_FRAME["title"], POSE_IN_FRAME
    try:
        d = orjson.loads(payload)
    except orjson.JSONDecodeError:
        return "", None
    kind = d.get("type") if isinstance(d, dict) else None
    if isinstance(kind, str) and kind in _RAW:  # passthrough views (states; alerts of older recordings)
        return kind, _RAW[kind]
    if topic == "/alerts":
        return LOG["title"], LOG
    return "", None


def pose_quaternion(quaternion: list[float], yaw: float) -> tuple[float, float, float, float]:
    """The mocap quaternion (x, y, z, w) when it agrees with the estimated yaw, else a yaw-only rotation.

    A DronePose carries the last mocap quaternion, identity on ticks without a fresh pose;
    the estimate's yaw is always valid, so it wins when the two disagree by > 0.1 rad."""
    qx, qy, qz, qw = (float(v) for v in quaternion)
    q_yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    if abs(qx * qx + qy * qy + qz * qz + qw * qw - 1.0) > 1e-3 or abs(math.remainder(q_yaw - yaw, math.tau)) > 0.1:
        return 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)
    return qx, qy, qz, qw


def _drone_pose(d: dict, payload: bytes, off: float) -> list[Out]:
    """Hot path (every drone, 10 Hz in recordings, every tick live): orjson, no validation."""
    name = d["name"]
    ts = stamp(d["t"] + off)
    x, y, z = _xyz(d["position"])
    qx, qy, qz, qw = pose_quaternion(d["quaternion"], float(d["yaw"]))
    for v in (x, y, z, qx, qy, qz, qw):
        if not math.isfinite(v):
            return []
    p = {"x": x, "y": y, "z": z}
    q = {"x": qx, "y": qy, "z": qz, "w": qw}
    pose = orjson.dumps({"timestamp": ts, "frame_id": WORLD, "pose": {"position": p, "orientation": q}})
    tf = orjson.dumps({"timestamp": ts, "parent_frame_id": WORLD, "child_frame_id": name, "translation": p,
                       "rotation": q})
    return [(f"/drones/{name}/pose", POSE_IN_FRAME["title"], POSE_IN_FRAME, pose),
            ("/tf", FRAME_TRANSFORM["title"], FRAME_TRANSFORM, tf)]


def _passthrough(topic_of):
    def fn(d: dict, payload: bytes, off: float) -> list[Out]:
        name = d["type"]
        return [(topic_of(d), name, _RAW[name], payload)]
    return fn


def _alert(d: dict, payload: bytes, off: float) -> list[Out]:
    """An alert as a foxglove.Log line: the Log panel shows and filters it by level."""
    log = {"timestamp": stamp(float(d["t"]) + off), "level": SEVERITY_LEVEL.get(str(d.get("severity")), LOG_LEVELS["warning"]),
           "message": f"{d['kind']}: {d['text']}", "name": f"gs.{d.get('drone') or 'fleet'}", "file": "", "line": 0}
    return [("/alerts", LOG["title"], LOG, _dump(log))]


def _path(d: dict, payload: bytes, off: float) -> list[Out]:
    ts, name = stamp(d["t"] + off), d["name"]
    eid = f"path/{name}"
    if len(d["waypoints"]) < 2:
        return [_scene("/scene/paths", [], [{"timestamp": ts, "type": 0, "id": eid}])]
    pts = [dict(zip("xyz", _xyz(p))) for p in d["waypoints"]]
    line = {"type": 0, "pose": _pose(0, 0, 0), "thickness": 2.0, "scale_invariant": True, "points": pts,
            "color": colour_of(name, 0.9), "colors": [], "indices": []}
    return [_scene("/scene/paths", [_entity(ts, eid, lines=[line],
                                            metadata=[{"key": "purpose", "value": str(d.get("purpose", ""))}])])]


def _event(d: dict, payload: bytes, off: float) -> list[Out]:
    ts = stamp(d["t"] + off)
    x, y, _ = _xyz(d["position"])
    r, g, b = EVENT_COLOURS.get(d["status"], (0.6, 0.6, 0.6))
    cyl = {"pose": _pose(x, y, 0.15), "size": {"x": 0.2, "y": 0.2, "z": 0.3}, "bottom_scale": 1.0, "top_scale": 0.0,
           "color": {"r": r, "g": g, "b": b, "a": 0.9}}
    label = f"{d['id']} m={d['m']} {d['status']}" + (f" {', '.join(d['uavs'])}" if d.get("uavs") else "")
    return [_scene("/scene/events", [_entity(ts, f"event/{d['id']}", cylinders=[cyl], texts=[_text(x, y, 0.45, label)],
                                             metadata=[{"key": "status", "value": d["status"]}])])]


def _coverage(d: dict, payload: bytes, off: float) -> list[Out]:
    ts = stamp(d["t"] + off)
    spheres = [{"pose": _pose(*_xyz(p)), "size": {"x": 0.08, "y": 0.08, "z": 0.08}, "color": colour_of(u, 0.6)}
               for u, p in zip(d["uavs"], d["positions"])]
    return [_scene("/scene/coverage", [_entity(ts, "coverage", spheres=spheres)])]


def _arena(d: dict, payload: bytes, off: float) -> list[Out]:
    ts = stamp(d["t"] + off)
    w, h = float(d["size"][0]), float(d["size"][1])
    top = float(d["size"][2]) if len(d["size"]) > 2 else float(d.get("ceiling", 3.0))
    outline = {"type": 1, "pose": _pose(0, 0, 0), "thickness": 3.0, "scale_invariant": True,
               "points": [{"x": 0.0, "y": 0.0, "z": 0.0}, {"x": w, "y": 0.0, "z": 0.0}, {"x": w, "y": h, "z": 0.0},
                          {"x": 0.0, "y": h, "z": 0.0}], "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0},
               "colors": [], "indices": []}
    cubes = []
    for lo, hi in d["obstacles"]:
        lz, hz = (float(lo[2]), float(hi[2])) if len(lo) > 2 else (0.0, top)
        cubes.append({"pose": _pose((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (lz + hz) / 2),
                      "size": {"x": float(hi[0] - lo[0]), "y": float(hi[1] - lo[1]), "z": hz - lz},
                      "color": {"r": 0.35, "g": 0.37, "b": 0.42, "a": 0.85}})
    return [_scene("/scene/arena", [_entity(ts, "arena", lines=[outline], cubes=cubes)])]


def region_runs(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Runs of equal owners along y in each x row of an (nx, ny) grid: (i, j0, length, owner), owner >= 0."""
    nx, ny = grid.shape
    change = np.ones((nx, ny), dtype=bool)
    change[:, 1:] = grid[:, 1:] != grid[:, :-1]
    i, j0 = np.nonzero(change)
    flat = i * ny + j0
    ends = np.r_[flat[1:], nx * ny]
    ends = np.minimum(ends, (i + 1) * ny)  # a run never crosses into the next x row
    length = ends - flat
    owner = grid[i, j0]
    keep = owner >= 0
    return i[keep], j0[keep], length[keep], owner[keep]


def _regions(d: dict, payload: bytes, off: float) -> list[Out]:
    from groundstation.bus.regions import Regions
    r = Regions(**{k: v for k, v in d.items() if k not in ("type", "v")})
    ts, res = stamp(r.t + off), float(r.resolution)
    entities = []
    layers: tuple[tuple[Literal["z1", "z2"], float, float], ...] = (("z1", 0.004, 0.35), ("z2", 0.012, 0.2))
    for which, z, alpha in layers:
        if which == "z2" and not r.z2:
            continue
        i, j0, length, owner = region_runs(r.grid(which))
        cols = [colour_of(u, alpha) for u in r.uavs]
        cubes = [{"pose": _pose((a + 0.5) * res, (b + n / 2) * res, z), "size": {"x": res, "y": n * res, "z": 0.004},
                  "color": cols[o]} for a, b, n, o in zip(i.tolist(), j0.tolist(), length.tolist(), owner.tolist())]
        entities.append(_entity(ts, f"regions/{which}", cubes=cubes))
    return [_scene("/scene/regions", entities)]


_TRANSLATORS = {
    "gs.DronePose": _drone_pose,
    "gs.DroneState": _passthrough(lambda d: f"/drones/{d['name']}/state"),
    "gs.Alert": _alert,
    "gs.Path": _path,
    "gs.EventStatus": _event,
    "gs.Coverage": _coverage,
    "gs.Arena": _arena,
    "gs.Regions": _regions,
}
# what `translate` draws: a recorder gives keys of any other message type (the fleet's telemetry, the
# clock) no view work at all rather than parsing each of their messages to draw nothing
translate.message_types = frozenset(_TRANSLATORS)  # type: ignore[attr-defined]
