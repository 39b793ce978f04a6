"""The CRTP side of one simulated Crazyflie: what the firmware does with each packet.

`SimFirmware(world, index)` answers link/platform/memory queries, serves the parameter
and log tables (TOC v2), runs log blocks, and forwards every commander, generic-commander
and localization packet to the shared physics/firmware model (`sim.world.SimWorld`) in the
units cflib's own functions take (degrees, deg/s, uint16 thrust, metres): the same inbox
the in-process sim driver uses, so both paths fly the same model.

The Kalman position variances (`kalman.varPX/PY/PZ`) follow a scalar Kalman filter per
axis: reset to the firmware's initial variances (100 m std in x/y, 1 m in z), shrunk by
each external pose (std `locSrv.extPosStdDev`), grown by process noise between poses, so
"estimator converged" means what it does on the real drone: poses are arriving.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import TypedDict

import numpy as np

from sim.crtp import protocol as p

INITIAL_VAR = np.array([100.0 ** 2, 100.0 ** 2, 1.0])  # firmware kalman stdDevInitialPosition_{xy,z}^2
PROCESS_NOISE = 0.01  # m^2/s position variance growth without measurements
EMERGENCY_WATCHDOG_S = 1.0  # firmware DEFAULT_EMERGENCY_STOP_TIMEOUT

PARAMS: list[tuple[p.TocEntry, float]] = [
    (p.TocEntry("stabilizer", "estimator", p.PARAM_UINT8), 1),
    (p.TocEntry("stabilizer", "controller", p.PARAM_UINT8), 1),
    (p.TocEntry("stabilizer", "stop", p.PARAM_UINT8), 0),
    (p.TocEntry("kalman", "resetEstimation", p.PARAM_UINT8), 0),
    (p.TocEntry("locSrv", "extPosStdDev", p.PARAM_FLOAT), 0.01),
    (p.TocEntry("locSrv", "extQuatStdDev", p.PARAM_FLOAT), 4.5e-3),
    (p.TocEntry("commander", "enHighLevel", p.PARAM_UINT8), 1),
    (p.TocEntry("flightmode", "stabModeYaw", p.PARAM_UINT8), 0),
    (p.TocEntry("pm", "lowVoltage", p.PARAM_FLOAT), 3.2),
    (p.TocEntry("firmware", "revision0", p.PARAM_UINT32, True), 0x5117C0DE),
    (p.TocEntry("firmware", "revision1", p.PARAM_UINT16, True), 0),
    (p.TocEntry("firmware", "modified", p.PARAM_UINT8, True), 0),
    (p.TocEntry("system", "selftestPassed", p.PARAM_UINT8, True), 1),
    (p.TocEntry("cpu", "flash", p.PARAM_UINT16, True), 1024),
]

LOGS: list[p.TocEntry] = [p.TocEntry("stateEstimate", n, p.LOG_FLOAT)
                          for n in ("x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw")]
LOGS += [p.TocEntry("pm", "vbat", p.LOG_FLOAT), p.TocEntry("pm", "state", p.LOG_INT8),
         p.TocEntry("pm", "batteryLevel", p.LOG_UINT8)]
LOGS += [p.TocEntry("kalman", f"var{a}", p.LOG_FLOAT) for a in ("PX", "PY", "PZ")]
LOGS += [p.TocEntry("supervisor", "info", p.LOG_UINT16), p.TocEntry("radio", "rssi", p.LOG_UINT8),
         p.TocEntry("radio", "isConnected", p.LOG_UINT8)]
LOGS += [p.TocEntry("locSrv", n, p.LOG_FLOAT) for n in ("x", "y", "z", "qx", "qy", "qz", "qw")]
LOGS += [p.TocEntry("locSrvZ", "tick", p.LOG_UINT16), p.TocEntry("sys", "tick", p.LOG_UINT32)]

# supervisor.info bits (supervisor.h / cflib supervisor.py)
SUP_CAN_BE_ARMED, SUP_IS_ARMED, SUP_CAN_FLY, SUP_IS_FLYING = 1 << 0, 1 << 1, 1 << 3, 1 << 4
SUP_IS_TUMBLED, SUP_IS_LOCKED, SUP_IS_CRASHED = 1 << 5, 1 << 6, 1 << 7
SUPERVISOR_BITS = {
    "locked": SUP_IS_LOCKED,
    "ready": SUP_CAN_BE_ARMED | SUP_IS_ARMED | SUP_CAN_FLY,
    "flying": SUP_CAN_BE_ARMED | SUP_IS_ARMED | SUP_CAN_FLY | SUP_IS_FLYING,
    "watchdog_level": SUP_CAN_BE_ARMED | SUP_IS_ARMED | SUP_CAN_FLY | SUP_IS_FLYING,
    "watchdog_cut": SUP_IS_LOCKED,
    "crashed": SUP_IS_CRASHED | SUP_IS_TUMBLED | SUP_IS_LOCKED,
    "motor_fault": SUP_IS_LOCKED,
}


@dataclass
class LogBlock:
    """A created log block: (fetch type code, variable index) pairs and its period."""

    items: list[tuple[str, int]]
    period_s: float = 0.1
    started: bool = False
    next_due: float = 0.0


@dataclass
class Counters:
    """Packets received by kind (for the benchmark: setpoints and poses per second)."""

    setpoint: int = 0
    pose: int = 0
    other: int = 0
    by_port: dict[int, int] = field(default_factory=dict)


class LogInputs(TypedDict):
    """One drone's log-variable inputs from the world (`log_row`): estimate (m, m/s), attitude
    (deg), battery (V) and the world's onboard state ("flying", "locked", ...)."""

    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float
    roll: float
    pitch: float
    yaw: float
    vbat: float
    onboard: str


class SimFirmware:
    """CRTP request handling for drone `index` of `world`; `handle` returns the reply packets."""

    def __init__(self, world, index: int, address_id: int = 0xE7) -> None:
        self.world = world
        self.index = index
        self.address_id = address_id
        self.param_entries = [e for e, _ in PARAMS]
        self.param_values = [float(v) for _, v in PARAMS]
        self._param_index = {e.full: k for k, e in enumerate(self.param_entries)}
        self._log_index = {e.full: k for k, e in enumerate(LOGS)}
        self.blocks: dict[int, LogBlock] = {}
        self.var = INITIAL_VAR.copy()
        self.ext_pose = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
        self.last_pose_t = -1.0
        self._var_t: float | None = None
        self.estop_deadline: float | None = None
        self.counters = Counters()
        self._t0 = None

    # ---- parameters -------------------------------------------------------------------
    def param(self, full: str) -> float:
        return self.param_values[self._param_index[full]]

    def _set_param(self, k: int, value: float) -> None:
        self.param_values[k] = value
        name = self.param_entries[k].full
        if name == "kalman.resetEstimation" and value:
            self.var = INITIAL_VAR.copy()
            self.last_pose_t = -1.0
        elif name == "stabilizer.stop" and value:
            self.world.send_stop_setpoint(self.index)
        setter = getattr(self.world, "set_param", None)
        if setter is not None:
            setter(self.index, name, value)

    def _param_packet(self, channel: int, payload: bytes) -> list[bytes]:
        if channel == 0:  # TOC
            if payload[0] == p.TOC_INFO_V2:
                return [p.packet(p.PORT_PARAM, 0, p.toc_info_v2(self.param_entries, log=False))]
            if payload[0] == p.TOC_ITEM_V2 and len(payload) >= 3:
                item = p.toc_item_v2(self.param_entries, struct.unpack_from("<H", payload, 1)[0], log=False)
                return [p.packet(p.PORT_PARAM, 0, item)] if item else []
            return []
        if len(payload) < 2:
            return []
        k = struct.unpack_from("<H", payload)[0]
        if channel == 1:  # read: id, status 0, value
            if k >= len(self.param_entries):
                return [p.packet(p.PORT_PARAM, 1, payload[:2] + bytes((p.ENOENT,)))]
            code = p.PARAM_TYPES[self.param_entries[k].type_id]
            return [p.packet(p.PORT_PARAM, 1, payload[:2] + b"\0" + p.pack_value(code, self.param_values[k]))]
        if channel == 2 and k < len(self.param_entries):  # write: echo id and the new value
            e = self.param_entries[k]
            code = p.PARAM_TYPES[e.type_id]
            if not e.read_only and len(payload) >= 2 + struct.calcsize(code):
                self._set_param(k, float(struct.unpack_from("<" + code, payload, 2)[0]))
            return [p.packet(p.PORT_PARAM, 2, payload[:2] + p.pack_value(code, self.param_values[k]))]
        return []

    # ---- logging ----------------------------------------------------------------------
    def _log_settings(self, payload: bytes, now: float) -> list[bytes]:
        cmd = payload[0]
        bid = payload[1] if len(payload) > 1 else 0

        def reply(status: int) -> list[bytes]:
            return [p.packet(p.PORT_LOG, 1, bytes((cmd, bid, status)))]

        if cmd == p.LOG_RESET:
            self.blocks.clear()
            return reply(0)
        if cmd in (p.LOG_CREATE_V2, p.LOG_APPEND_V2):
            if cmd == p.LOG_CREATE_V2 and bid in self.blocks:
                return reply(p.EEXIST)
            if cmd == p.LOG_APPEND_V2 and bid not in self.blocks:
                return reply(p.ENOENT)
            if cmd == p.LOG_CREATE_V2 and len(self.blocks) >= p.LOG_MAX_BLOCKS:
                return reply(p.ENOMEM)
            items = []
            for off in range(2, len(payload) - 2, 3):
                types, var = payload[off], struct.unpack_from("<H", payload, off + 1)[0]
                fetch = types & 0x0F
                if var >= len(LOGS) or fetch not in p.LOG_TYPES:
                    return reply(p.ENOENT)
                items.append((p.LOG_TYPES[fetch], var))
            block = self.blocks.get(bid) or LogBlock([])
            size = sum(struct.calcsize(c) for c, _ in block.items + items)
            if size > p.LOG_MAX_PAYLOAD:
                return reply(p.E2BIG)
            block.items += items
            self.blocks[bid] = block
            return reply(0)
        if cmd == p.LOG_START:
            if bid not in self.blocks or len(payload) < 3:
                return reply(p.ENOENT)
            block = self.blocks[bid]
            block.period_s = max(payload[2], 1) * 0.01
            block.started, block.next_due = True, now
            return reply(0)
        if cmd == p.LOG_STOP:
            if bid not in self.blocks:
                return reply(p.ENOENT)
            self.blocks[bid].started = False
            return reply(0)
        if cmd == p.LOG_DELETE:
            return reply(0 if self.blocks.pop(bid, None) is not None else p.ENOENT)
        return reply(p.ENOEXEC)

    def log_row(self, now: float, state: LogInputs) -> list[float]:
        """Values of every log variable, in TOC order, from the world's readouts (`state`)."""
        self._grow_variance(now)
        vbat = state["vbat"]
        low = self.param("pm.lowVoltage")
        row = {
            "pm.vbat": vbat, "pm.state": 3 if vbat < low else 0,
            "pm.batteryLevel": float(np.clip((vbat - 3.0) / 1.2 * 100.0, 0, 100)),
            "kalman.varPX": self.var[0], "kalman.varPY": self.var[1], "kalman.varPZ": self.var[2],
            "supervisor.info": SUPERVISOR_BITS.get(state["onboard"], SUP_IS_LOCKED),
            "radio.rssi": 35.0, "radio.isConnected": 1.0,
            "locSrvZ.tick": (self.last_pose_t * 1000.0) % 65536 if self.last_pose_t >= 0 else 0.0,
            "sys.tick": (now * 1000.0) % 2 ** 32,
            "stateEstimate.x": state["x"], "stateEstimate.y": state["y"], "stateEstimate.z": state["z"],
            "stateEstimate.vx": state["vx"], "stateEstimate.vy": state["vy"], "stateEstimate.vz": state["vz"],
            "stateEstimate.roll": state["roll"], "stateEstimate.pitch": state["pitch"], "stateEstimate.yaw": state["yaw"],
        }
        for k, n in enumerate(("x", "y", "z", "qx", "qy", "qz", "qw")):
            row[f"locSrv.{n}"] = self.ext_pose[k]
        return [row[e.full] for e in LOGS]

    def due_logs(self, now: float, row_fn) -> list[bytes]:
        """Log-data packets whose period has come; `row_fn()` gives the row (computed lazily)."""
        due = [(bid, b) for bid, b in self.blocks.items() if b.started and now >= b.next_due - 1e-4]
        if not due:
            return []
        row = row_fn()
        ts = int(now * 1000.0) & 0xFFFFFF
        out = []
        for bid, b in due:
            data = b"".join(p.pack_value(code, row[var]) for code, var in b.items)
            out.append(p.packet(p.PORT_LOG, 2, bytes((bid, ts & 0xFF, (ts >> 8) & 0xFF, ts >> 16)) + data))
            b.next_due = max(b.next_due + b.period_s, now - b.period_s)
        return out

    # ---- estimator --------------------------------------------------------------------
    def _grow_variance(self, now: float) -> None:
        if self._var_t is not None and now > self._var_t:
            self.var = self.var + PROCESS_NOISE * (now - self._var_t)
        self._var_t = now

    def _pose(self, now: float, pos, quat=None) -> None:
        self._grow_variance(now)
        std2 = self.param("locSrv.extPosStdDev") ** 2
        self.var = self.var * std2 / (self.var + std2)
        self.ext_pose[:3] = pos
        if quat is not None:
            self.ext_pose[3:] = quat
        self.last_pose_t = now
        self.counters.pose += 1
        q = self.ext_pose[3:]
        self.world.send_extpose(self.index, float(pos[0]), float(pos[1]), float(pos[2]),
                                float(q[0]), float(q[1]), float(q[2]), float(q[3]))

    def packed_pose(self, now: float, x_mm: int, y_mm: int, z_mm: int, comp: int) -> None:
        """This drone's item of an EXT_POSE_PACKED packet (mm, compressed quaternion)."""
        self._pose(now, (x_mm / 1000.0, y_mm / 1000.0, z_mm / 1000.0), p.decompress_quaternion(comp))

    def _localization(self, channel: int, payload: bytes, now: float) -> None:
        if channel == p.LOC_EXT_POSITION_CH and len(payload) >= 12:
            self._pose(now, struct.unpack_from("<fff", payload))
        elif channel == p.LOC_GENERIC_CH and payload:
            kind = payload[0]
            if kind == p.LOC_EXT_POSE and len(payload) >= 29:
                v = struct.unpack_from("<7f", payload, 1)
                self._pose(now, v[:3], v[3:])
            elif kind == p.LOC_EXT_POSE_PACKED:
                for ident, x, y, z, comp in p.iter_pose_packed(payload):
                    if ident == self.address_id:  # other items are peers' poses (peer localization)
                        self.packed_pose(now, x, y, z, comp)
            elif kind == p.LOC_EMERGENCY_STOP:
                self.world.send_stop_setpoint(self.index)
            elif kind == p.LOC_EMERGENCY_STOP_WATCHDOG:
                self.estop_deadline = now + EMERGENCY_WATCHDOG_S
        elif channel == p.LOC_EXT_POSITION_PACKED_CH:
            ids, pos = p.decode_position_packed(payload)
            for k in np.flatnonzero(ids == self.address_id):
                self._pose(now, pos[k])

    # ---- setpoints --------------------------------------------------------------------
    def _generic(self, channel: int, payload: bytes) -> None:
        w, i = self.world, self.index
        if channel == 1:
            if payload[0] == p.META_NOTIFY_SETPOINT_STOP:
                w.send_notify_setpoint_stop(i)
            return
        kind = payload[0]
        self.counters.setpoint += 1
        if kind == p.TYPE_STOP:
            w.send_stop_setpoint(i)
            return
        if len(payload) < 17:
            return
        a, b, c, d = struct.unpack_from("<4f", payload, 1)
        if kind == p.TYPE_VELOCITY_WORLD:
            w.send_velocity_world_setpoint(i, a, b, c, d)
        elif kind == p.TYPE_VELOCITY_WORLD_LEGACY:  # cflib negated the yaw rate for old firmware
            w.send_velocity_world_setpoint(i, a, b, c, -d)
        elif kind == p.TYPE_HOVER:
            w.send_hover_setpoint(i, a, b, c, d)
        elif kind == p.TYPE_HOVER_LEGACY:
            w.send_hover_setpoint(i, a, b, -c, d)
        elif kind == p.TYPE_POSITION:
            w.send_position_setpoint(i, a, b, c, d)

    def handle(self, data: bytes, now: float) -> list[bytes]:
        """One received datagram -> the reply datagrams (possibly none)."""
        if not data:
            return []
        h, payload = data[0], data[1:]
        if p.is_null(h):
            return [b"\xff"]  # answers cflib's UDP scan probe
        port, channel = p.split_header(h)
        self.counters.by_port[port] = self.counters.by_port.get(port, 0) + 1
        if port == p.PORT_COMMANDER and channel == 0 and len(payload) >= 14:
            roll, pitch_wire, yawrate, thrust = struct.unpack_from("<fffH", payload)
            self.counters.setpoint += 1
            # cflib packs -pitch; the inbox takes cflib's own argument convention
            self.world.send_setpoint(self.index, roll, -pitch_wire, yawrate, thrust)
            return []
        if port == p.PORT_GENERIC and payload:
            self._generic(channel, payload)
            return []
        if port == p.PORT_LOCALIZATION:
            self._localization(channel, payload, now)
            return []
        if port == p.PORT_LINK:
            if channel == 0:  # echo (cflib latency ping)
                return [data]
            if channel == 1:  # source: the magic string tells cflib to ask for the protocol version
                return [p.packet(p.PORT_LINK, 1, p.MAGIC)]
            return []
        if port == p.PORT_PLATFORM and channel == 1 and payload:
            if payload[0] == 0:
                return [p.packet(p.PORT_PLATFORM, 1, bytes((0, p.PROTOCOL_VERSION)))]
            if payload[0] == 1:
                return [p.packet(p.PORT_PLATFORM, 1, b"\x01sim-crtp-1.0")]
            return []
        if port == p.PORT_MEM and channel == 0 and payload:
            if payload[0] == 1:  # number of memories: none
                return [p.packet(p.PORT_MEM, 0, b"\x01\x00")]
            return []
        if port == p.PORT_PARAM and payload:
            return self._param_packet(channel, payload)
        if port == p.PORT_LOG and payload:
            if channel == 0:
                if payload[0] == p.TOC_INFO_V2:
                    return [p.packet(p.PORT_LOG, 0, p.toc_info_v2(LOGS, log=True))]
                if payload[0] == p.TOC_ITEM_V2 and len(payload) >= 3:
                    item = p.toc_item_v2(LOGS, struct.unpack_from("<H", payload, 1)[0], log=True)
                    return [p.packet(p.PORT_LOG, 0, item)] if item else []
                return []
            if channel == 1:
                return self._log_settings(payload, now)
        return []

    def check_watchdogs(self, now: float) -> None:
        """Emergency-stop watchdog: once armed, motors stop unless refreshed within 1 s."""
        if self.estop_deadline is not None and now > self.estop_deadline:
            self.world.send_stop_setpoint(self.index)
            self.estop_deadline = None
