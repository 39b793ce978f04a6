"""ROS 2 visibility without a ROS install: drone poses as geometry_msgs/PoseStamped over rmw_zenoh.

rmw_zenoh (ROS 2 Jazzy and later) maps a topic to the Zenoh key

    <domain>/<topic without leading slash>/<type>/<type hash>
    e.g. 0/cf1/pose/geometry_msgs::msg::dds_::PoseStamped_/RIHS01_10f3786d...4cd8

with a CDR (little-endian, XCDR1) payload and an attachment (int64 sequence number,
int64 source timestamp ns, 16-byte publisher GID, in zenoh-ext serialization), and finds
publishers through liveliness tokens

    @ros2_lv/<domain>/<zid>/<node id>/<entity id>/<NN|MP>/<enclave>/<namespace>/<node>[/<topic>/<type>/<hash>/<qos>]

with '/' inside names mangled to '%'. `Ros2Bridge(bus)` subscribes `<prefix>/drone/*/pose`
and republishes each pose that way, so `ros2 topic echo /cf1/pose` on a machine running
rmw_zenoh (connected to the same Zenoh network, e.g. through `rmw_zenohd`) sees the fleet.
Limits: poses only, publish only (no ROS commands come back), no type-description
service (ROS tools that ask for it get no answer), Jazzy key format (Humble's rmw_zenoh
differs: pass `type_hash="TypeHashNotSupported"` and expect discovery to fail there).
"""
from __future__ import annotations

import json
import re
import struct
import threading
import time
from dataclasses import dataclass
from typing import Any

import xxhash

from groundstation.interop.foxglove_schemas import pose_quaternion

POSE_STAMPED_TYPE = "geometry_msgs::msg::dds_::PoseStamped_"
POSE_STAMPED_HASH = "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"  # REP 2011, Jazzy
# rmw_zenoh's own QoS defaults (rmw_zenoh_cpp/src/detail/qos.cpp): a token field equal to these is left empty
ZENOH_DEFAULTS = {"reliability": 1, "durability": 2, "history": 1, "depth": 42}  # RELIABLE, VOLATILE, KEEP_LAST, 42
CDR_LE = b"\x00\x01\x00\x00"  # encapsulation: plain CDR, little endian


# ---- CDR ---------------------------------------------------------------------------------------
def encode_pose_stamped(sec: int, nanosec: int, frame_id: str, position: Any, orientation: Any) -> bytes:
    """geometry_msgs/PoseStamped -> CDR bytes (std_msgs/Header{stamp{int32 sec, uint32 nanosec}, string frame_id},
    Pose{Point{float64 x,y,z}, Quaternion{float64 x,y,z,w}}); alignment counted after the 4-byte header."""
    fid = frame_id.encode("utf-8") + b"\x00"
    body = struct.pack("<iII", int(sec), int(nanosec), len(fid)) + fid
    body += b"\x00" * (-len(body) % 8)  # float64 aligns to 8
    body += struct.pack("<7d", *(float(v) for v in position), *(float(v) for v in orientation))
    return CDR_LE + body


def decode_pose_stamped(data: bytes) -> dict:
    """CDR bytes -> {"sec", "nanosec", "frame_id", "position": (x, y, z), "orientation": (x, y, z, w)}."""
    if data[:4] != CDR_LE:
        raise ValueError(f"not little-endian CDR (encapsulation {data[:4].hex()})")
    body = data[4:]
    sec, nanosec, n = struct.unpack_from("<iII", body, 0)
    off = 12
    raw = body[off:off + n]
    if n == 0 or len(raw) != n or raw[-1:] != b"\x00":
        raise ValueError("frame_id string is not NUL-terminated")
    off += n
    off += -off % 8
    vals = struct.unpack_from("<7d", body, off)
    if off + 56 != len(body):
        raise ValueError(f"{len(body) - off - 56} trailing bytes after the pose")
    return {"sec": sec, "nanosec": nanosec, "frame_id": raw[:-1].decode("utf-8"),
            "position": vals[:3], "orientation": vals[3:]}


def qos_keyexpr(reliability: int = 1, durability: int = 2, history: int = 1, depth: int = 10) -> str:
    """The QoS part of a liveliness token as rmw_zenoh's `qos_to_keyexpr` writes it:
    `<reliability>:<durability>:<history>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:<liveliness>,<lease s>,<ns>`,
    each field empty when it equals rmw_zenoh's default (reliable, volatile, keep_last, depth 42,
    infinite deadline / lifespan / lease, automatic liveliness). Values are the rmw enum numbers
    (rmw/types.h: reliability 1 reliable, 2 best effort; durability 1 transient local, 2 volatile;
    history 1 keep last, 2 keep all). rclcpp's default profile (depth 10) is `::,10:,:,:,,`."""
    def f(name: str, value: int) -> str:
        return "" if value == ZENOH_DEFAULTS[name] else str(value)

    return (f"{f('reliability', reliability)}:{f('durability', durability)}:{f('history', history)},"
            f"{f('depth', depth)}:,:,:,,")


DEFAULT_QOS = qos_keyexpr()  # rmw_qos_profile_default: reliable, volatile, keep_last 10


# ---- keys ------------------------------------------------------------------------------------
def ros_name(drone: str) -> str:
    """A drone name as a ROS name segment: '-' is not allowed there, '_' is."""
    name = drone.replace("-", "_")
    if not re.match(r"^[A-Za-z][A-Za-z0-9_]*$", name):
        raise ValueError(f"{drone!r} cannot be a ROS name")
    return name


def mangle(name: str) -> str:
    return name.replace("/", "%")


def topic_keyexpr(domain: int, topic: str, type_name: str = POSE_STAMPED_TYPE, type_hash: str = POSE_STAMPED_HASH) -> str:
    return f"{domain}/{topic.strip('/')}/{type_name}/{type_hash}"


def node_token(domain: int, zid: str, node_id: int, namespace: str, node: str, enclave: str = "/") -> str:
    return f"@ros2_lv/{domain}/{zid}/{node_id}/{node_id}/NN/{mangle(enclave)}/{mangle(namespace)}/{node}"


def publisher_token(domain: int, zid: str, node_id: int, entity_id: int, namespace: str, node: str, topic: str,
                    type_name: str = POSE_STAMPED_TYPE, type_hash: str = POSE_STAMPED_HASH, qos: str = DEFAULT_QOS,
                    enclave: str = "/") -> str:
    return (f"@ros2_lv/{domain}/{zid}/{node_id}/{entity_id}/MP/{mangle(enclave)}/{mangle(namespace)}/{node}/"
            f"{mangle(topic)}/{type_name}/{type_hash}/{qos}")


def gid(token: str) -> bytes:
    """The 16-byte GID rmw_zenoh gives an entity: XXH3-128 (seed 0) of its liveliness key expression,
    the low 64 bits then the high 64 bits, each little-endian (`memcpy` of `low64`, `high64` on the
    little-endian machines ROS runs on) - what `ros2 topic info -v` shows."""
    return xxhash.xxh3_128_intdigest(token.encode()).to_bytes(16, "little")


def attachment(sequence_number: int, timestamp_ns: int, source_gid: bytes) -> bytes:
    """rmw_zenoh attachment in zenoh-ext serialization: int64, int64, then a length-prefixed 16-byte array."""
    if len(source_gid) != 16:
        raise ValueError("gid must be 16 bytes")
    return struct.pack("<qqB", sequence_number, timestamp_ns, 16) + source_gid


def parse_attachment(data: bytes) -> tuple[int, int, bytes]:
    seq, ts, n = struct.unpack_from("<qqB", data, 0)
    if n != 16 or len(data) != 33:
        raise ValueError("not an rmw_zenoh attachment")
    return seq, ts, data[17:]


# ---- bridge ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Ros2Options:
    domain: int = 0
    namespace: str = "/"  # ROS namespace of the topics, e.g. "/lab" -> /lab/cf1/pose
    node: str = "groundstation"
    frame_id: str = "world"
    type_hash: str = POSE_STAMPED_HASH

    def validate(self) -> None:
        if not 0 <= self.domain <= 232:
            raise ValueError(f"domain: ROS domain ids are 0..232, got {self.domain}")
        if not re.match(r"^(/[A-Za-z][A-Za-z0-9_]*)*/?$", self.namespace):
            raise ValueError(f"namespace: {self.namespace!r} is not a ROS namespace such as /lab")
        if not re.match(r"^[A-Za-z][A-Za-z0-9_]*$", self.node):
            raise ValueError(f"node: {self.node!r} is not a ROS node name")


class Ros2Bridge:
    """Republish `<prefix>/drone/<name>/pose` as PoseStamped on `<namespace>/<name>/pose` (ROS topic names)."""

    def __init__(self, bus: Any, options: Ros2Options | None = None) -> None:
        import zenoh

        self.options = o = options or Ros2Options()
        o.validate()
        self.bus = bus
        self.session = bus.session
        self.zid = str(self.session.info.zid())
        self._zenoh = zenoh
        self._lock = threading.Lock()
        self._pubs: dict[str, tuple[Any, Any, bytes]] = {}  # drone -> (publisher, token, gid)
        self._seq: dict[str, int] = {}
        self.count = 0
        self._node = self.session.liveliness().declare_token(node_token(o.domain, self.zid, 0, o.namespace, o.node))
        self._sub = bus.subscribe(f"{bus.keys.prefix}/drone/*/pose", self._on_pose)
        self._closed = False

    def topic(self, drone: str) -> str:
        ns = self.options.namespace.rstrip("/")
        return f"{ns}/{drone}/pose"

    def _publisher(self, drone: str) -> tuple[Any, bytes]:
        with self._lock:
            entry = self._pubs.get(drone)
            if entry is None:
                o = self.options
                topic = self.topic(drone)
                token_key = publisher_token(o.domain, self.zid, 0, len(self._pubs) + 10, o.namespace, o.node, topic,
                                            type_hash=o.type_hash)
                pub = self.session.declare_publisher(topic_keyexpr(o.domain, topic, type_hash=o.type_hash),
                                                     encoding=self._zenoh.Encoding.APPLICATION_CDR)
                token = self.session.liveliness().declare_token(token_key)
                entry = (pub, token, gid(token_key))
                self._pubs[drone] = entry
                self._seq[drone] = 0
            return entry[0], entry[2]

    def _on_pose(self, key: str, payload: bytes) -> None:
        if self._closed:
            return
        try:
            d = json.loads(payload)
            name = ros_name(str(d["name"]))
            t = time.time_ns()
            data = encode_pose_stamped(t // 1_000_000_000, t % 1_000_000_000, self.options.frame_id,
                                       d["position"], pose_quaternion(d["quaternion"], float(d["yaw"])))
        except (ValueError, KeyError, TypeError, struct.error):
            return
        pub, g = self._publisher(name)
        self._seq[name] += 1
        pub.put(data, attachment=attachment(self._seq[name], t, g))
        self.count += 1

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for obj in [self._sub, self._node] + [x for p, tok, _ in self._pubs.values() for x in (tok, p)]:
            try:
                obj.undeclare()
            except Exception:
                pass
