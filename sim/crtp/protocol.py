"""CRTP wire formats the simulated Crazyflie speaks: pure encode/decode functions.

Packet layout on cflib's UDP link: one datagram per packet, byte 0 the CRTP header
(port << 4 | 0b1100 | channel), then up to 30 payload bytes (cflib `crtp/udpdriver.py`).
Formats follow crazyflie-firmware (`crtp_commander_rpyt.c`, `crtp_commander_generic.c`,
`crtp_localization_service.c`, `param_logic.c`, `log.c`, `platformservice.c`) and the
cflib 0.1.3x client side (`param.py`, `log.py`, `toc.py`, `localization.py`).
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

import numpy as np

MAX_PAYLOAD = 30
PROTOCOL_VERSION = 12  # >= 4: TOC v2; > 8: generic types 8/9/10; >= 11: param misc v2; >= 12: supervisor port
MAGIC = b"Bitcraze Crazyflie"

# ports (crtp.h)
PORT_CONSOLE, PORT_PARAM, PORT_COMMANDER, PORT_MEM, PORT_LOG = 0, 2, 3, 4, 5
PORT_LOCALIZATION, PORT_GENERIC, PORT_HL, PORT_SUPERVISOR = 6, 7, 8, 9
PORT_PLATFORM, PORT_LINK = 13, 15

# generic commander setpoint types (crtp_commander_generic.c)
TYPE_STOP, TYPE_VELOCITY_WORLD_LEGACY, TYPE_HOVER_LEGACY = 0, 1, 5
TYPE_POSITION, TYPE_VELOCITY_WORLD, TYPE_HOVER = 7, 8, 10
META_NOTIFY_SETPOINT_STOP = 0

# localization (crtp_localization_service.h)
LOC_EXT_POSITION_CH, LOC_GENERIC_CH, LOC_EXT_POSITION_PACKED_CH = 0, 1, 2
LOC_EMERGENCY_STOP, LOC_EMERGENCY_STOP_WATCHDOG, LOC_EXT_POSE, LOC_EXT_POSE_PACKED = 3, 4, 8, 9
POSE_ITEM = struct.Struct("<BhhhI")  # extPosePackedItem: id, x, y, z (mm), compressed quaternion
POSITION_ITEM = struct.Struct("<Bhhh")  # extPositionPackedItem
POSES_PER_PACKET = (MAX_PAYLOAD - 1) // POSE_ITEM.size  # 2
POSITIONS_PER_PACKET = MAX_PAYLOAD // POSITION_ITEM.size  # 4

# log / param TOC commands
TOC_ITEM_V2, TOC_INFO_V2 = 2, 3
LOG_CREATE, LOG_APPEND, LOG_DELETE, LOG_START, LOG_STOP, LOG_RESET = 0, 1, 2, 3, 4, 5
LOG_CREATE_V2, LOG_APPEND_V2 = 6, 7
ENOENT, E2BIG, ENOMEM, EEXIST, ENOEXEC, EACCES = 2, 7, 12, 17, 8, 13
LOG_MAX_BLOCKS, LOG_MAX_PAYLOAD = 16, 26

# log variable types (log.h): id -> (struct code, size)
LOG_TYPES = {1: "B", 2: "H", 3: "I", 4: "b", 5: "h", 6: "i", 7: "f", 8: "e"}
LOG_UINT8, LOG_UINT16, LOG_UINT32, LOG_INT8, LOG_INT16, LOG_INT32, LOG_FLOAT, LOG_FP16 = 1, 2, 3, 4, 5, 6, 7, 8
# param types (param.h): bits 0-3 type, 0x40 read-only
PARAM_TYPES = {0x08: "B", 0x09: "H", 0x0A: "I", 0x00: "b", 0x01: "h", 0x02: "i", 0x06: "f"}
PARAM_UINT8, PARAM_UINT16, PARAM_UINT32, PARAM_INT8, PARAM_FLOAT = 0x08, 0x09, 0x0A, 0x00, 0x06
PARAM_RO, PARAM_EXTENDED = 0x40, 0x10


def header(port: int, channel: int) -> int:
    """CRTP header byte as cflib builds it (link bits 2-3 set)."""
    return ((port & 0x0F) << 4) | 0x0C | (channel & 0x03)


def split_header(h: int) -> tuple[int, int]:
    return (h >> 4) & 0x0F, h & 0x03


def packet(port: int, channel: int, payload: bytes) -> bytes:
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"CRTP payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    return bytes((header(port, channel),)) + payload


def is_null(h: int) -> bool:
    """Null packet (0xFF, or port 15 channel 3), used by cflib's UDP scan as a probe."""
    return (h & 0xF3) == 0xF3


@dataclass(frozen=True)
class TocEntry:
    """One log variable or parameter: `group.name`, type id, read-only and extended-type
    (persistent) flags (params)."""

    group: str
    name: str
    type_id: int
    read_only: bool = False
    extended: bool = False

    @property
    def full(self) -> str:
        return f"{self.group}.{self.name}"


def toc_crc(entries: list[TocEntry]) -> int:
    """A CRC32 over the table so cflib's TOC cache hits exactly when the table is unchanged."""
    blob = b"".join(f"{e.group}.{e.name}:{e.type_id}:{int(e.read_only)}:{int(e.extended)};".encode() for e in entries)
    return zlib.crc32(blob) & 0xFFFFFFFF


def toc_info_v2(entries: list[TocEntry], log: bool) -> bytes:
    """CMD_TOC_INFO_V2 reply payload: count (uint16), crc (uint32) [, log: max packet, max ops]."""
    body = struct.pack("<BHI", TOC_INFO_V2, len(entries), toc_crc(entries))
    return body + (bytes((LOG_MAX_BLOCKS, 128)) if log else b"")


def toc_item_v2(entries: list[TocEntry], index: int, log: bool) -> bytes | None:
    """CMD_TOC_ITEM_V2 reply payload: index (uint16), type byte, group\\0name\\0 (None if no such index)."""
    if not 0 <= index < len(entries):
        return None
    e = entries[index]
    type_byte = e.type_id | (0 if log else (PARAM_RO if e.read_only else 0) | (PARAM_EXTENDED if e.extended else 0))
    return struct.pack("<BHB", TOC_ITEM_V2, index, type_byte) + e.group.encode() + b"\0" + e.name.encode() + b"\0"


def pack_value(type_code: str, value: float) -> bytes:
    """Pack one number as a little-endian C type, clamping integers to their range."""
    if type_code in "fe":
        return struct.pack("<" + type_code, float(value))
    bits = struct.calcsize(type_code) * 8
    lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if type_code.islower() else (0, (1 << bits) - 1)
    return struct.pack("<" + type_code, int(min(max(round(float(value)), lo), hi)))


# --- quaternion compression (firmware quatcompress.h), vectorised -------------------------

_MASK9 = (1 << 9) - 1


def decompress_quaternions(comp: np.ndarray) -> np.ndarray:
    """(n,) uint32 -> (n, 4) unit quaternions x, y, z, w (firmware quatdecompress)."""
    c = np.atleast_1d(np.asarray(comp, dtype=np.uint64)).copy()
    n = len(c)
    q = np.zeros((n, 4))
    i_largest = (c >> np.uint64(30)).astype(int)
    sum_sq = np.zeros(n)
    for i in range(3, -1, -1):
        use = i_largest != i
        mag = (c & np.uint64(_MASK9)).astype(float)
        neg = ((c >> np.uint64(9)) & np.uint64(1)).astype(bool)
        val = mag / _MASK9 / np.sqrt(2.0)
        val = np.where(neg, -val, val)
        q[:, i] = np.where(use, val, 0.0)
        sum_sq += np.where(use, val * val, 0.0)
        c = np.where(use, c >> np.uint64(10), c)
    q[np.arange(n), i_largest] = np.sqrt(np.maximum(1.0 - sum_sq, 0.0))
    return q


def decompress_quaternion(comp: int) -> tuple[float, float, float, float]:
    """One uint32 -> unit quaternion (x, y, z, w); scalar twin of `decompress_quaternions`."""
    big = comp >> 30
    q = [0.0, 0.0, 0.0, 0.0]
    ss = 0.0
    for i in (3, 2, 1, 0):
        if i != big:
            v = (comp & _MASK9) / (_MASK9 * 1.4142135623730951)
            if (comp >> 9) & 1:
                v = -v
            comp >>= 10
            q[i] = v
            ss += v * v
    q[big] = max(1.0 - ss, 0.0) ** 0.5
    return q[0], q[1], q[2], q[3]


def iter_pose_packed(payload: bytes):
    """Items of an EXT_POSE_PACKED payload as (id, x, y, z, comp) with positions in mm, no
    decompression (cheap: a receiver decompresses only its own item)."""
    return POSE_ITEM.iter_unpack(payload[1:1 + ((len(payload) - 1) // POSE_ITEM.size) * POSE_ITEM.size])


def decode_pose_packed(payload: bytes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """EXT_POSE_PACKED payload -> ids (n,), positions (n, 3) m, quaternions (n, 4) x, y, z, w."""
    if not payload or payload[0] != LOC_EXT_POSE_PACKED:
        raise ValueError("not an EXT_POSE_PACKED payload")
    count = (len(payload) - 1) // POSE_ITEM.size
    raw = np.frombuffer(payload[1:1 + count * POSE_ITEM.size],
                        dtype=np.dtype([("id", "u1"), ("x", "<i2"), ("y", "<i2"), ("z", "<i2"), ("q", "<u4")]))
    pos = np.stack([raw["x"], raw["y"], raw["z"]], axis=1).astype(float) / 1000.0
    return raw["id"].astype(int), pos, decompress_quaternions(raw["q"])


def decode_position_packed(payload: bytes) -> tuple[np.ndarray, np.ndarray]:
    """EXT_POSITION_PACKED payload -> ids (n,), positions (n, 3) m."""
    count = len(payload) // POSITION_ITEM.size
    raw = np.frombuffer(payload[:count * POSITION_ITEM.size],
                        dtype=np.dtype([("id", "u1"), ("x", "<i2"), ("y", "<i2"), ("z", "<i2")]))
    return raw["id"].astype(int), np.stack([raw["x"], raw["y"], raw["z"]], axis=1).astype(float) / 1000.0
