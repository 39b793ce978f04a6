"""The CRTP side of one simulated Crazyflie 2.1: what its firmware does with each packet.

`SimFirmware(world, index)` serves the real firmware's parameter and log tables (TOC v2,
`sim.crtp.toc`), runs log blocks, answers the link, platform, memory, parameter-misc
(persistent parameters, set by name), supervisor and high-level-commander ports, and forwards
every setpoint and external pose to the shared physics and firmware model
(`sim.world.SimWorld`) in the units cflib's own functions take (degrees, deg/s, uint16
thrust, metres): the same inbox the in-process sim driver uses.

Behaviour and its firmware source:
- supervisor (`supervisor.c`): arming, flying / landed, tumble, emergency stop
  (`sim.crtp.supervisor`); setpoints reach the motors only in the states that allow them;
- commander priorities (`commander.c`): a streamed setpoint disables the high-level
  planner; `notify_setpoint_stop` relaxes the priority so the planner's setpoints fly;
- high-level commander (`crtp_commander_high_level.c`, `sim.crtp.planner`), evaluated at
  100 Hz into position setpoints for the onboard PID position controller, group masks;
- Kalman position variances (`kalman_core.c`): reset to 100^2 / 1 m^2 and capped at
  MAX_COVARIANCE 100, shrunk by each external pose (std `locSrv.extPosStdDev`), grown by
  process noise between poses, so they settle once poses arrive;
- parameters that change the flight: PID gains (`pid_attitude`, `pid_rate`, `posCtlPid`,
  `velCtlPid`), `stabilizer.estimator` (external poses feed only the Kalman filter, 2),
  `kalman.resetEstimation` (restart at `kalman.initialX/Y/Z`), `commander.enHighLevel`,
  `locSrv.extPosStdDev`, `pm.lowVoltage`, `stabilizer.stop`, `hlCommander.groupmask`,
  `supervisor.*`. Every controller choice flies the PID model (the others are not modelled).
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import TypedDict

import numpy as np

from sim import firmware as kfw
from sim.crtp import planner as pl
from sim.crtp import protocol as p
from sim.crtp import supervisor as sv
from sim.crtp.toc import EXTENDED_PERSISTENT, LOGS, PARAM_SPECS, PARAMS
from sim.dynamics import rotor_force_np

INITIAL_VAR = np.array([100.0 ** 2, 100.0 ** 2, 1.0])  # kalman stdDevInitialPosition_{xy,z}^2
MAX_COVARIANCE = 100.0  # kalman_core.c
PROCESS_NOISE = 0.01  # m^2/s position variance growth without measurements
EMERGENCY_WATCHDOG_S = 1.0  # supervisor.c DEFAULT_EMERGENCY_STOP_WATCHDOG_TIMEOUT
HL_PERIOD_S = 0.01  # RATE_HL_COMMANDER 100 Hz
HL_TRAJECTORIES = 10  # NUM_TRAJECTORY_DEFINITIONS
TRAJ_MEM_SIZE, EEPROM_SIZE = 4096, 8192  # crtp_commander_high_level.c; 24AA64 EEPROM
DECK_MEM_SIZE = 0x10000000
MEM_TYPE_I2C, MEM_TYPE_TRAJ, MEM_TYPE_DECK = 0x00, 0x12, 0x19
EIO, EBUSY, ENOEXEC, EINVAL = 5, 16, 8, 22
PRIO_LOWEST, PRIO_HL, PRIO_CRTP = 0, 1, 2  # commander.h COMMANDER_PRIORITY_*

# parameter name -> world controller gain (sim.firmware G_*)
GAIN_PARAMS: dict[str, int] = {
    "pid_attitude.roll_kp": kfw.G_ROLL_KP, "pid_attitude.roll_ki": kfw.G_ROLL_KI, "pid_attitude.roll_kd": kfw.G_ROLL_KD,
    "pid_attitude.pitch_kp": kfw.G_PITCH_KP, "pid_attitude.pitch_ki": kfw.G_PITCH_KI,
    "pid_attitude.pitch_kd": kfw.G_PITCH_KD, "pid_attitude.yaw_kp": kfw.G_YAW_KP, "pid_attitude.yaw_ki": kfw.G_YAW_KI,
    "pid_attitude.yaw_kd": kfw.G_YAW_KD, "pid_rate.roll_kp": kfw.G_RR_KP, "pid_rate.roll_ki": kfw.G_RR_KI,
    "pid_rate.roll_kd": kfw.G_RR_KD, "pid_rate.pitch_kp": kfw.G_PR_KP, "pid_rate.pitch_ki": kfw.G_PR_KI,
    "pid_rate.pitch_kd": kfw.G_PR_KD, "pid_rate.yaw_kp": kfw.G_YR_KP, "pid_rate.yaw_ki": kfw.G_YR_KI,
    "pid_rate.yaw_kd": kfw.G_YR_KD, "posCtlPid.xKp": kfw.G_X_KP, "posCtlPid.xKi": kfw.G_X_KI,
    "posCtlPid.yKp": kfw.G_Y_KP, "posCtlPid.yKi": kfw.G_Y_KI, "posCtlPid.zKp": kfw.G_Z_KP, "posCtlPid.zKi": kfw.G_Z_KI,
    "velCtlPid.vxKp": kfw.G_VX_KP, "velCtlPid.vxKi": kfw.G_VX_KI, "velCtlPid.vyKp": kfw.G_VY_KP,
    "velCtlPid.vyKi": kfw.G_VY_KI, "velCtlPid.vzKp": kfw.G_VZ_KP, "velCtlPid.vzKi": kfw.G_VZ_KI,
    "posCtlPid.thrustBase": kfw.G_THRUST_BASE, "posCtlPid.thrustMin": kfw.G_THRUST_MIN,
    "posCtlPid.rLimit": kfw.G_R_LIMIT, "posCtlPid.pLimit": kfw.G_P_LIMIT, "posCtlPid.xVelMax": kfw.G_XY_VMAX,
    "posCtlPid.zVelMax": kfw.G_Z_VMAX,
}

# param misc channel commands (param_logic.c; cflib param.py)
MISC_SETBYNAME, MISC_VALUE_UPDATED, MISC_GET_EXTENDED_TYPE, MISC_PERSISTENT_STORE = 0, 1, 2, 3
MISC_PERSISTENT_GET_STATE, MISC_PERSISTENT_CLEAR, MISC_GET_DEFAULT_VALUE = 4, 5, 6
MISC_GET_EXTENDED_TYPE_V2, MISC_GET_DEFAULT_VALUE_V2 = 7, 8

# high-level commander commands (crtp_commander_high_level.c, cflib high_level_commander.py)
HL_SET_GROUP_MASK, HL_STOP, HL_GO_TO, HL_START_TRAJECTORY, HL_DEFINE_TRAJECTORY = 0, 3, 4, 5, 6
HL_TAKEOFF_2, HL_LAND_2, HL_TAKEOFF_WITH_VELOCITY, HL_LAND_WITH_VELOCITY = 7, 8, 9, 10
HL_GO_TO_2, HL_START_TRAJECTORY_2 = 12, 13
TRAJ_POLY4D, TRAJ_POLY4D_COMPRESSED, TRAJ_LOCATION_MEM = 0, 1, 1

# supervisor port (crtp_supervisor.c)
SUP_CH_INFO, SUP_CH_COMMAND, SUP_GET_STATE_BITFIELD = 0, 1, 0x0C
SUP_ARM, SUP_RECOVER, SUP_EMERGENCY_STOP, SUP_EMERGENCY_STOP_WATCHDOG, SUP_RESPONSE = 1, 2, 3, 4, 0x80
PLATFORM_REQUEST_ARMING, PLATFORM_REQUEST_CRASH_RECOVERY = 1, 2
TYPE_FULL_STATE = 6  # crtp_commander_generic.c fullStateDecoder (pos, vel, acc int16 mm; compressed quaternion)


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


def config_block(channel: int = 80, speed: int = 2, address: int = 0xE7E7E7E7E7) -> bytes:
    """The EEPROM's config block, version 1 (cflib mem/i2c_element.py: magic "0xBC", version,
    channel, speed, pitch and roll trim, 5-byte address, checksum)."""
    body = b"0xBC" + struct.pack("<BBBffBI", 1, channel, speed, 0.0, 0.0, address >> 32, address & 0xFFFFFFFF)
    return body + bytes((sum(body) % 256,))


class SimFirmware:
    """CRTP request handling for drone `index` of `world`; `handle` returns the reply packets,
    `tick` runs the periodic firmware (supervisor, high-level commander, watchdogs)."""

    def __init__(self, world, index: int, address_id: int = 0xE7, auto_arming: bool = True) -> None:
        self.world = world
        self.index = index
        self.address_id = address_id
        self.param_entries = [e for e, _ in PARAMS]
        self.param_values = [float(v) for _, v in PARAMS]
        self.persistent = [s.persistent for s in PARAM_SPECS]
        self.stored: dict[int, float] = {}  # persistent parameters in the EEPROM
        self._param_index = {e.full: k for k, e in enumerate(self.param_entries)}
        self._log_names = [e.full for e in LOGS]
        self.blocks: dict[int, LogBlock] = {}
        self.var = np.minimum(INITIAL_VAR, MAX_COVARIANCE)
        self.ext_pose = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
        self.last_pose_t = -1.0
        self._var_t: float | None = None
        self.estop_deadline: float | None = None
        self.estop = False
        self.counters = Counters()
        self.supervisor = sv.Supervisor(auto_arming)
        for _ in range(2):  # boot: pre-flight checks pass, a Crazyflie 2.1 arms itself
            self.supervisor.update(0.0, sv.Inputs(False, (0.0, 0.0, 1.0), False, False, False, False))
        self.planner = pl.Planner()
        self.priority = PRIO_LOWEST
        self.traj_mem = bytearray(TRAJ_MEM_SIZE)
        self.eeprom = bytearray(EEPROM_SIZE)
        self.eeprom[:21] = config_block(address=0xE7E7E7E700 | (address_id & 0xFF))
        self.traj_defs: dict[int, tuple[int, int, int]] = {}  # id -> (type, offset, n_pieces)
        self.target = np.full(4, math.nan)  # last position setpoint x, y, z (m), yaw (deg)
        self._stream_t: float | None = None  # last streamed setpoint (None: none since a stop)
        self._hl_t = -math.inf
        self._hl_stop_sent = False
        self._motors_cut = False

    # ---- parameters -------------------------------------------------------------------
    def param(self, full: str) -> float:
        return self.param_values[self._param_index[full]]

    def set_param(self, full: str, value: float) -> None:
        """Set a parameter as a parameter write from the ground would (with its effects)."""
        self._set_param(self._param_index[full], float(value))

    def _set_param(self, k: int, value: float) -> None:
        self.param_values[k] = value
        name = self.param_entries[k].full
        w, i = self.world, self.index
        if name in GAIN_PARAMS and hasattr(w, "set_gain"):
            w.set_gain(i, GAIN_PARAMS[name], value)
        elif name == "posCtlPid.yVelMax" and hasattr(w, "set_gain"):
            w.set_gain(i, kfw.G_XY_VMAX, value)
        elif name == "kalman.resetEstimation" and value:
            self.reset_estimator()
            self.param_values[k] = 0.0  # estimator_kalman.c clears the flag once reset
        elif name == "stabilizer.stop":
            self.estop = self.estop or bool(value)
        elif name == "supervisor.tmblChckEn":
            self.supervisor.tumble_check = bool(value)
        elif name == "supervisor.landedTimeout":
            self.supervisor.landed_timeout_s = value / 1000.0
        elif name == "supervisor.prefltTimeout":
            self.supervisor.preflight_timeout_s = value / 1000.0

    def reset_estimator(self) -> None:
        """Kalman reset: variances to their initial values (capped), estimate to initialX/Y/Z."""
        self.var = np.minimum(INITIAL_VAR, MAX_COVARIANCE)
        self.last_pose_t = -1.0
        if hasattr(self.world, "reset_estimator"):
            self.world.reset_estimator(self.index, [self.param("kalman.initialX"), self.param("kalman.initialY"),
                                                    self.param("kalman.initialZ")])

    def _value_bytes(self, k: int, value: float | None = None) -> bytes:
        return p.pack_value(p.PARAM_TYPES[self.param_entries[k].type_id], self.param_values[k] if value is None else value)

    def _param_packet(self, channel: int, payload: bytes) -> list[bytes]:
        if channel == 0:  # TOC
            if payload[0] == p.TOC_INFO_V2:
                return [p.packet(p.PORT_PARAM, 0, p.toc_info_v2(self.param_entries, log=False))]
            if payload[0] == p.TOC_ITEM_V2 and len(payload) >= 3:
                item = p.toc_item_v2(self.param_entries, struct.unpack_from("<H", payload, 1)[0], log=False)
                return [p.packet(p.PORT_PARAM, 0, item if item else bytes((p.TOC_ITEM_V2,)) + payload[1:3])]
            return []
        if channel == 3:
            return self._param_misc(payload)
        if len(payload) < 2:
            return []
        k = struct.unpack_from("<H", payload)[0]
        if channel == 1:  # read: id, status 0, value
            if k >= len(self.param_entries):
                return [p.packet(p.PORT_PARAM, 1, payload[:2] + bytes((p.ENOENT,)))]
            return [p.packet(p.PORT_PARAM, 1, payload[:2] + b"\0" + self._value_bytes(k))]
        if channel == 2 and k < len(self.param_entries):  # write: echo id and the new value
            e = self.param_entries[k]
            code = p.PARAM_TYPES[e.type_id]
            if not e.read_only and len(payload) >= 2 + struct.calcsize(code):
                self._set_param(k, float(struct.unpack_from("<" + code, payload, 2)[0]))
            return [p.packet(p.PORT_PARAM, 2, payload[:2] + self._value_bytes(k))]
        return []

    def _param_misc(self, payload: bytes) -> list[bytes]:
        """param_logic.c paramMiscProcess: set by name (what cflib's set_value_raw sends),
        extended types, default values, the persistent-parameter API."""
        cmd = payload[0]

        def reply(body: bytes) -> list[bytes]:
            return [p.packet(p.PORT_PARAM, 3, bytes((cmd,)) + body)]

        if cmd == MISC_SETBYNAME:
            parts = payload[1:].split(b"\0", 2)
            if len(parts) < 3:
                return []
            name_bytes = payload[1:1 + len(parts[0]) + len(parts[1]) + 2]
            rest = parts[2]
            k = self._param_index.get(f"{parts[0].decode(errors='replace')}.{parts[1].decode(errors='replace')}")
            if k is None:
                return reply(name_bytes + bytes((p.ENOENT,)))
            e = self.param_entries[k]
            code = p.PARAM_TYPES[e.type_id]
            if not rest or rest[0] != e.type_id or len(rest) < 1 + struct.calcsize(code):
                return reply(name_bytes + bytes((EINVAL,)))
            if e.read_only:
                return reply(name_bytes + bytes((p.EACCES,)))
            self._set_param(k, float(struct.unpack_from("<" + code, rest, 1)[0]))
            return reply(name_bytes + b"\0")
        if len(payload) < 3:
            return []
        ident = payload[1:3]
        k = struct.unpack_from("<H", payload, 1)[0]
        if k >= len(self.param_entries):
            return reply(ident + bytes((p.ENOENT,)))
        if cmd == MISC_GET_EXTENDED_TYPE:
            return reply(ident + bytes((EXTENDED_PERSISTENT if self.persistent[k] else 0,)))
        if cmd == MISC_GET_EXTENDED_TYPE_V2:
            return reply(ident + bytes((0, EXTENDED_PERSISTENT if self.persistent[k] else 0)))
        default = PARAMS[k][1]
        if cmd == MISC_GET_DEFAULT_VALUE:
            return reply(ident + self._value_bytes(k, default))
        if cmd == MISC_GET_DEFAULT_VALUE_V2:
            return reply(ident + b"\0" + self._value_bytes(k, default))
        if cmd in (MISC_PERSISTENT_STORE, MISC_PERSISTENT_GET_STATE, MISC_PERSISTENT_CLEAR) and not self.persistent[k]:
            return reply(ident + bytes((p.ENOENT,)))
        if cmd == MISC_PERSISTENT_STORE:
            self.stored[k] = self.param_values[k]
            return reply(ident + b"\0")
        if cmd == MISC_PERSISTENT_CLEAR:
            self.stored.pop(k, None)
            return reply(ident + b"\0")
        if cmd == MISC_PERSISTENT_GET_STATE:
            if k in self.stored:
                return reply(ident + b"\x01" + self._value_bytes(k, default) + self._value_bytes(k, self.stored[k]))
            return reply(ident + b"\0" + self._value_bytes(k, default))
        return reply(ident + bytes((ENOEXEC,)))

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

    def _body_acc(self) -> tuple[float, float, float]:
        """Accelerometer (g, body frame): thrust / weight in flight, the floor's push at rest."""
        w, i = self.world, self.index
        x = getattr(w, "x", None)
        if x is None:
            return (0.0, 0.0, 1.0)
        qx, qy = float(x[i, 6]), float(x[i, 7])
        r33 = 1.0 - 2.0 * (qx * qx + qy * qy)
        if x[i, 2] <= 1e-4:
            return (0.0, 0.0, r33)
        thrust = float(np.sum(rotor_force_np(x[i, 13:17], w.prm) * w.rotor_health[i]))
        return (0.0, 0.0, thrust / (w.params.mass * w.params.g))

    def log_row(self, now: float, state: LogInputs) -> dict[str, float]:
        """Values of the modelled log variables by name (the others read 0, as on a drone
        without the module's hardware)."""
        self._grow_variance(now)
        vbat = state["vbat"]
        low = self.param("pm.lowVoltage")
        info = self.supervisor_info(now)
        row = {
            "pm.vbat": vbat, "pm.vbatMV": vbat * 1000.0, "pm.state": 3 if vbat < low else 0,
            "pm.batteryLevel": float(np.clip((vbat - 3.0) / 1.2 * 100.0, 0, 100)),
            "kalman.varPX": self.var[0], "kalman.varPY": self.var[1], "kalman.varPZ": self.var[2],
            "kalman.varX": self.var[0], "kalman.varY": self.var[1], "kalman.varZ": self.var[2],
            "kalman.stateX": state["x"], "kalman.stateY": state["y"], "kalman.stateZ": state["z"],
            "supervisor.info": info, "sys.canfly": float(bool(info & sv.CAN_FLY)),
            "sys.isFlying": float(bool(info & sv.IS_FLYING)), "sys.isTumbled": float(bool(info & sv.IS_TUMBLED)),
            "radio.rssi": 35.0, "radio.isConnected": 1.0, "radio.numRxUc": sum(self.counters.by_port.values()) % 65536,
            "locSrvZ.tick": (self.last_pose_t * 1000.0) % 65536 if self.last_pose_t >= 0 else 0.0,
            "stateEstimate.x": state["x"], "stateEstimate.y": state["y"], "stateEstimate.z": state["z"],
            "stateEstimate.vx": state["vx"], "stateEstimate.vy": state["vy"], "stateEstimate.vz": state["vz"],
            "stateEstimate.roll": state["roll"], "stateEstimate.pitch": state["pitch"], "stateEstimate.yaw": state["yaw"],
            "stabilizer.roll": state["roll"], "stabilizer.pitch": state["pitch"], "stabilizer.yaw": state["yaw"],
            "baro.asl": state["z"], "sensfusion6.isInit": 1.0, "sensfusion6.isCalibrated": 1.0,
        }
        cy, sy = math.cos(math.radians(state["yaw"])), math.sin(math.radians(state["yaw"]))
        row["kalman.statePX"] = state["vx"] * cy + state["vy"] * sy
        row["kalman.statePY"] = -state["vx"] * sy + state["vy"] * cy
        row["kalman.statePZ"] = state["vz"]
        for k, n in enumerate(("x", "y", "z", "qx", "qy", "qz", "qw")):
            row[f"locSrv.{n}"] = self.ext_pose[k]
        row["ext_pos.X"], row["ext_pos.Y"], row["ext_pos.Z"] = self.ext_pose[:3]
        w, i = self.world, self.index
        fw = getattr(w, "fw", None)
        if fw is not None:
            m = fw[i, kfw.F_M:kfw.F_M + 4]
            for j in range(4):
                row[f"motor.m{j + 1}"] = row[f"motor.m{j + 1}req"] = float(m[j])
            thrust = float(np.mean(m))
            row["stabilizer.thrust"] = row["controller.cmd_thrust"] = row["controller.actuatorThrust"] = thrust
            row["controller.roll"], row["controller.pitch"] = float(fw[i, kfw.F_ROLL_D]), float(fw[i, kfw.F_PITCH_D])
            q = w.x[i, 6:10]
            row["stateEstimate.qx"], row["stateEstimate.qy"], row["stateEstimate.qz"], row["stateEstimate.qw"] = map(float, q)
            rates = np.degrees(w.x[i, 10:13])
            row["gyro.x"], row["gyro.y"], row["gyro.z"] = map(float, rates)
            row["acc.x"], row["acc.y"], row["acc.z"] = self._body_acc()
        if not math.isnan(self.target[0]):
            for k, n in enumerate(("x", "y", "z")):
                row[f"ctrltarget.{n}"] = row[f"posCtl.target{n.upper()}"] = float(self.target[k])
            row["ctrltarget.yaw"] = float(self.target[3])
        return row

    def due_logs(self, now: float, row_fn) -> list[bytes]:
        """Log-data packets whose period has come; `row_fn()` gives the row (computed lazily)."""
        due = [(bid, b) for bid, b in self.blocks.items() if b.started and now >= b.next_due - 1e-4]
        if not due:
            return []
        row = row_fn()
        ts = int(now * 1000.0) & 0xFFFFFF
        out = []
        names = self._log_names
        for bid, b in due:
            data = b"".join(p.pack_value(code, row.get(names[var], 0.0)) for code, var in b.items)
            out.append(p.packet(p.PORT_LOG, 2, bytes((bid, ts & 0xFF, (ts >> 8) & 0xFF, ts >> 16)) + data))
            b.next_due = max(b.next_due + b.period_s, now - b.period_s)
        return out

    # ---- estimator --------------------------------------------------------------------
    def _grow_variance(self, now: float) -> None:
        if self._var_t is not None and now > self._var_t and self.param("stabilizer.estimator") == 2:
            self.var = np.minimum(self.var + PROCESS_NOISE * (now - self._var_t), MAX_COVARIANCE)
        self._var_t = now

    def _pose(self, now: float, pos, quat=None) -> None:
        self.counters.pose += 1
        self.ext_pose[:3] = pos
        if quat is not None:
            self.ext_pose[3:] = quat
        if self.param("stabilizer.estimator") != 2:  # only the Kalman filter takes external poses
            return
        self._grow_variance(now)
        std2 = self.param("locSrv.extPosStdDev") ** 2
        self.var = self.var * std2 / (self.var + std2)
        self.last_pose_t = now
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
                self._emergency_stop()
            elif kind == p.LOC_EMERGENCY_STOP_WATCHDOG:
                self.estop_deadline = now + EMERGENCY_WATCHDOG_S
        elif channel == p.LOC_EXT_POSITION_PACKED_CH:
            ids, pos = p.decode_position_packed(payload)
            for k in np.flatnonzero(ids == self.address_id):
                self._pose(now, pos[k])

    def _emergency_stop(self) -> None:
        """crtp_localization_service.c: emergency stop -> supervisor locked (reboot needed)."""
        self.estop = True
        self._cut_motors()

    def _cut_motors(self) -> None:
        if not self._motors_cut:
            self._motors_cut = True
            self.world.send_stop_setpoint(self.index)

    # ---- setpoints --------------------------------------------------------------------
    def _streamed(self, now: float) -> bool:
        """A low-level setpoint arrived (commander.c): CRTP priority, the planner forgets its
        plan; False if the supervisor does not let the motors run (null setpoint instead)."""
        self.counters.setpoint += 1
        self.priority = PRIO_CRTP
        self.planner.disable()
        self._stream_t = now
        if not self.supervisor.motors_allowed:
            self._cut_motors()
            return False
        self._motors_cut = False
        return True

    def _generic(self, channel: int, payload: bytes, now: float) -> None:
        w, i = self.world, self.index
        if channel == 1:
            if payload[0] == p.META_NOTIFY_SETPOINT_STOP:
                remain = struct.unpack_from("<I", payload, 1)[0] if len(payload) >= 5 else 0
                self.priority = PRIO_LOWEST  # commanderRelaxPriority
                self._stream_t = None
                w.send_notify_setpoint_stop(i, remain) if remain else w.send_notify_setpoint_stop(i)
            return
        kind = payload[0]
        if kind == p.TYPE_STOP:
            self._streamed(now)
            self._stream_t = None
            w.send_stop_setpoint(i)
            return
        if kind == TYPE_FULL_STATE and len(payload) >= 29:
            if self._streamed(now):
                x, y, z = (v / 1000.0 for v in struct.unpack_from("<hhh", payload, 1))
                qx, qy, qz, qw = p.decompress_quaternion(struct.unpack_from("<I", payload, 19)[0])
                yaw = math.degrees(math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz)))
                self.target[:] = (x, y, z, yaw)
                w.send_position_setpoint(i, x, y, z, yaw)
            return
        if len(payload) < 17:
            return
        a, b, c, d = struct.unpack_from("<4f", payload, 1)
        if kind not in (p.TYPE_VELOCITY_WORLD, p.TYPE_VELOCITY_WORLD_LEGACY, p.TYPE_HOVER, p.TYPE_HOVER_LEGACY,
                        p.TYPE_POSITION):
            return
        if not self._streamed(now):
            return
        if kind == p.TYPE_VELOCITY_WORLD:
            w.send_velocity_world_setpoint(i, a, b, c, d)
        elif kind == p.TYPE_VELOCITY_WORLD_LEGACY:  # cflib negated the yaw rate for old firmware
            w.send_velocity_world_setpoint(i, a, b, c, -d)
        elif kind == p.TYPE_HOVER:
            w.send_hover_setpoint(i, a, b, c, d)
        elif kind == p.TYPE_HOVER_LEGACY:
            w.send_hover_setpoint(i, a, b, -c, d)
        elif kind == p.TYPE_POSITION:
            self.target[:] = (a, b, c, d)
            w.send_position_setpoint(i, a, b, c, d)

    # ---- high-level commander -----------------------------------------------------------
    def _state_pos_yaw(self) -> tuple[np.ndarray, float]:
        w, i = self.world, self.index
        est = getattr(w, "estimates", None)
        pos = np.asarray(est if est is not None else w.positions, dtype=float)[i]
        return pos, float(np.asarray(w.yaws)[i])

    def _in_group(self, mask: int) -> bool:
        return mask == 0 or (mask & int(self.param("hlCommander.groupmask"))) != 0

    def _high_level(self, payload: bytes, now: float) -> list[bytes]:
        """crtp_commander_high_level.c handleCommand; the reply repeats the first three bytes
        with the result code in the fourth, as the firmware's task does."""
        cmd = payload[0]
        try:
            ret = self._hl_command(cmd, payload[1:], now)
        except struct.error:
            ret = EINVAL
        head = (payload[:3] + b"\0\0\0")[:3]
        return [p.packet(p.PORT_HL, 0, head + bytes((ret & 0xFF,)))]

    def _hl_command(self, cmd: int, d: bytes, now: float) -> int:
        pl_ = self.planner
        blocked = not self.supervisor.motors_allowed
        if cmd == HL_SET_GROUP_MASK:
            self._set_param(self._param_index["hlCommander.groupmask"], float(d[0]))
            return 0
        if cmd == HL_DEFINE_TRAJECTORY:
            tid, loc, kind, offset, n = struct.unpack_from("<BBBIB", d)
            if tid >= HL_TRAJECTORIES or loc != TRAJ_LOCATION_MEM:
                return ENOEXEC
            self.traj_defs[tid] = (kind, offset, n)
            return 0
        mask = d[0] if d else 0
        if cmd == HL_STOP:
            if self._in_group(mask):
                pl_.stop()
            return 0
        if blocked:
            return EBUSY
        if not self._in_group(mask):
            return 0
        pos, yaw = self._state_pos_yaw()
        start = None if not (pl_.disabled or pl_.stopped) else pl.Goal(pos, np.zeros(3), np.zeros(3), math.radians(yaw))
        yaw_rad = math.radians(yaw)
        if cmd in (HL_TAKEOFF_2, HL_LAND_2):
            _, height, hyaw, use_current, duration = struct.unpack_from("<BffBf", d)
            hyaw = yaw_rad if use_current else hyaw
            fn = pl_.takeoff if cmd == HL_TAKEOFF_2 else pl_.land
            return fn(pos, yaw_rad, height, hyaw, duration, now)
        if cmd in (HL_TAKEOFF_WITH_VELOCITY, HL_LAND_WITH_VELOCITY):
            _, height, relative, hyaw, use_current, velocity = struct.unpack_from("<BfBfBf", d)
            hyaw = yaw_rad if use_current else hyaw
            z = float(pos[2])
            if cmd == HL_TAKEOFF_WITH_VELOCITY:
                height = height + z if relative else height
                v = velocity if velocity > 0 else self.param("hlCommander.vtoff")
                return pl_.takeoff(pos, yaw_rad, height, hyaw, abs(height - z) / v, now)
            height = z - height if relative else height
            v = velocity if velocity > 0 else self.param("hlCommander.vland")
            return pl_.land(pos, yaw_rad, height, hyaw, abs(height - z) / v, now)
        if cmd == HL_GO_TO:
            _, relative, x, y, z, gyaw, duration = struct.unpack_from("<BBfffff", d)
            return pl_.go_to(start, bool(relative), (x, y, z), gyaw, duration, now)
        if cmd == HL_GO_TO_2:
            _, relative, linear, x, y, z, gyaw, duration = struct.unpack_from("<BBBfffff", d)
            return pl_.go_to(start, bool(relative), (x, y, z), gyaw, duration, now, linear=bool(linear))
        if cmd in (HL_START_TRAJECTORY, HL_START_TRAJECTORY_2):
            if cmd == HL_START_TRAJECTORY:
                _, relative, reverse, tid, scale = struct.unpack_from("<BBBBf", d)
                relative_yaw = 0
            else:
                _, relative, relative_yaw, reverse, tid, scale = struct.unpack_from("<BBBBBf", d)
            if tid not in self.traj_defs:
                return ENOEXEC
            kind, offset, n = self.traj_defs[tid]
            try:
                if kind == TRAJ_POLY4D:
                    pieces = pl.decode_poly4d(bytes(self.traj_mem), offset, n)
                elif kind == TRAJ_POLY4D_COMPRESSED:
                    if scale != 1.0 or reverse:  # the firmware refuses these for compressed ones
                        return ENOEXEC
                    pieces = pl.decode_compressed(bytes(self.traj_mem), offset)
                else:
                    return ENOEXEC
            except ValueError:
                return EINVAL
            goal = start if start is not None else self.planner.current_goal(now)
            cur = goal.pos if goal is not None else pos
            return pl_.start_trajectory(pieces, now, scale, bool(reverse), bool(relative), bool(relative_yaw),
                                        cur, yaw_rad)
        return ENOEXEC

    def hl_bits(self, now: float) -> int:
        s = self.planner.state
        bits = 0
        if s in (pl.FLYING, pl.TAKING_OFF, pl.LANDING):
            bits |= sv.HL_ACTIVE
        if self.planner.finished(now):
            bits |= sv.HL_FINISHED
        if s == pl.DISABLED:
            bits |= sv.HL_DISABLED
        return bits

    def supervisor_info(self, now: float) -> int:
        return self.supervisor.info(self.hl_bits(now))

    def _hl_step(self, now: float) -> None:
        """crtpCommanderHighLevelGetSetpoint at 100 Hz: the plan's goal as a position setpoint
        when no streamed setpoint holds a higher priority."""
        if now - self._hl_t < HL_PERIOD_S - 1e-6 or self.priority > PRIO_HL or self.planner.disabled:
            return
        self._hl_t = now
        if not self.param("commander.enHighLevel"):
            return
        goal = self.planner.current_goal(now)
        if goal is None:  # stopped: the null setpoint, motors off
            if not self._hl_stop_sent:
                self._hl_stop_sent = True
                self.world.send_stop_setpoint(self.index)
            return
        if not self.supervisor.motors_allowed:
            self._cut_motors()
            return
        self.priority = PRIO_HL
        self._hl_stop_sent = False
        self._motors_cut = False
        yaw = math.degrees(goal.yaw)
        self.target[:] = (*goal.pos, yaw)
        self.world.send_position_setpoint(self.index, float(goal.pos[0]), float(goal.pos[1]), float(goal.pos[2]), yaw)

    # ---- supervisor, platform, memory ----------------------------------------------------
    def _supervisor_packet(self, channel: int, payload: bytes) -> list[bytes]:
        cmd = payload[0]
        if channel == SUP_CH_INFO:
            if cmd == SUP_GET_STATE_BITFIELD:
                info = self.supervisor_info(self._now)
                return [p.packet(p.PORT_SUPERVISOR, 0, bytes((SUP_RESPONSE | cmd,)) + struct.pack("<H", info))]
            if cmd <= 10:  # one bit each, CMD_CAN_BE_ARMED .. CMD_HL_CONTROL_DISABLED
                bit = (self.supervisor_info(self._now) >> cmd) & 1
                return [p.packet(p.PORT_SUPERVISOR, 0, bytes((SUP_RESPONSE | cmd, bit)))]
            return []
        if channel == SUP_CH_COMMAND:
            if cmd == SUP_ARM and len(payload) >= 2:
                ok = self.supervisor.request_arming(bool(payload[1]))
                return [p.packet(p.PORT_SUPERVISOR, 1, bytes((SUP_RESPONSE | cmd, ok, self.supervisor.armed)))]
            if cmd == SUP_RECOVER:
                ok = self._recover()
                return [p.packet(p.PORT_SUPERVISOR, 1, bytes((SUP_RESPONSE | cmd, ok, not self.supervisor.crashed)))]
            if cmd == SUP_EMERGENCY_STOP:
                self._emergency_stop()
            elif cmd == SUP_EMERGENCY_STOP_WATCHDOG:
                self.estop_deadline = self._now + EMERGENCY_WATCHDOG_S
        return []

    def _recover(self) -> bool:
        ok = self.supervisor.request_recovery()
        if ok and hasattr(self.world, "recover"):
            self.world.recover(self.index)
        return ok

    def _platform(self, channel: int, payload: bytes) -> list[bytes]:
        if channel == 0:  # platform commands (platformservice.c)
            if payload[0] == PLATFORM_REQUEST_ARMING and len(payload) >= 2:
                self.supervisor.request_arming(bool(payload[1]))
            elif payload[0] == PLATFORM_REQUEST_CRASH_RECOVERY:
                self._recover()
            return []
        if channel == 1:  # version
            if payload[0] == 0:
                return [p.packet(p.PORT_PLATFORM, 1, bytes((0, p.PROTOCOL_VERSION)))]
            if payload[0] == 1:
                return [p.packet(p.PORT_PLATFORM, 1, b"\x01sim-crtp-2.0")]
            if payload[0] == 2:
                return [p.packet(p.PORT_PLATFORM, 1, b"\x02Crazyflie 2.1")]
        return []  # app channel (2): no app is built into a stock firmware, packets are dropped

    def _memories(self) -> list[tuple[int, int, bytearray | None]]:
        """(type, size, backing) per memory id: EEPROM, trajectory memory, deck memory."""
        return [(MEM_TYPE_I2C, EEPROM_SIZE, self.eeprom), (MEM_TYPE_TRAJ, TRAJ_MEM_SIZE, self.traj_mem),
                (MEM_TYPE_DECK, DECK_MEM_SIZE, None)]

    def _deck_info(self, addr: int, n: int) -> bytes | None:
        """deck_memory.c: version 3 then 8 deck-memory descriptors, all empty without decks."""
        info = bytes((3,)) + bytes(8 * 0x20)
        return info[addr:addr + n] if addr + n <= len(info) else None

    def _mem(self, channel: int, payload: bytes) -> list[bytes]:
        """mem.c: memory table (channel 0), read (1), write (2); status 0 or EIO."""
        mems = self._memories()
        if channel == 0:
            if payload[0] == 0:
                return [p.packet(p.PORT_MEM, 0, b"\x00\x01")]
            if payload[0] == 1:
                return [p.packet(p.PORT_MEM, 0, bytes((1, len(mems))))]
            if payload[0] == 2 and len(payload) >= 2:
                mid = payload[1]
                if mid >= len(mems):
                    return [p.packet(p.PORT_MEM, 0, bytes((2, mid)))]
                kind, size, _ = mems[mid]
                return [p.packet(p.PORT_MEM, 0, bytes((2, mid, kind)) + struct.pack("<I", size) + bytes(8))]
            return []
        if len(payload) < 5:
            return []
        mid = payload[0]
        (addr,) = struct.unpack_from("<I", payload, 1)
        head = payload[:5]
        if channel == 1 and len(payload) >= 6:
            n = payload[5]
            data: bytes | None = None
            if mid < len(mems) and n <= 24:
                kind, size, back = mems[mid]
                if back is not None and addr + n <= size:
                    data = bytes(back[addr:addr + n])
                elif kind == MEM_TYPE_DECK:
                    data = self._deck_info(addr, n)
            if data is None:
                return [p.packet(p.PORT_MEM, 1, head + bytes((EIO,)))]
            return [p.packet(p.PORT_MEM, 1, head + b"\0" + data)]
        if channel == 2:
            data = payload[5:]
            ok = False
            if mid < len(mems):
                _, size, back = mems[mid]
                if back is not None and addr + len(data) <= size:
                    back[addr:addr + len(data)] = data
                    ok = True
            return [p.packet(p.PORT_MEM, 2, head + bytes((0 if ok else EIO,)))]
        return []

    # ---- dispatch ------------------------------------------------------------------------
    _now = 0.0

    def handle(self, data: bytes, now: float) -> list[bytes]:
        """One received datagram -> the reply datagrams (possibly none)."""
        if not data:
            return []
        self._now = now
        h, payload = data[0], data[1:]
        if p.is_null(h):
            return [b"\xff"]  # answers cflib's UDP scan probe
        port, channel = p.split_header(h)
        self.counters.by_port[port] = self.counters.by_port.get(port, 0) + 1
        if port == p.PORT_COMMANDER and channel == 0 and len(payload) >= 14:
            roll, pitch_wire, yawrate, thrust = struct.unpack_from("<fffH", payload)
            if self._streamed(now):
                # cflib packs -pitch; the inbox takes cflib's own argument convention
                self.world.send_setpoint(self.index, roll, -pitch_wire, yawrate, thrust)
            return []
        if port == p.PORT_GENERIC and payload:
            self._generic(channel, payload, now)
            return []
        if port == p.PORT_LOCALIZATION:
            self._localization(channel, payload, now)
            return []
        if port == p.PORT_HL and payload:
            return self._high_level(payload, now)
        if port == p.PORT_SUPERVISOR and payload:
            return self._supervisor_packet(channel, payload)
        if port == p.PORT_LINK:
            if channel == 0:  # echo (cflib latency ping, link bandwidth checks)
                return [data]
            if channel == 1:  # source: the magic string tells cflib to ask for the protocol version
                return [p.packet(p.PORT_LINK, 1, p.MAGIC)]
            return []
        if port == p.PORT_PLATFORM and payload:
            return self._platform(channel, payload)
        if port == p.PORT_MEM and payload:
            return self._mem(channel, payload)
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

    def tick(self, now: float) -> None:
        """The periodic firmware between packets: emergency-stop watchdog, supervisor (its
        inputs from the world), the high-level commander."""
        self._now = now
        if self.estop_deadline is not None and now > self.estop_deadline:
            self.estop_deadline = None
            self._emergency_stop()
        w, i = self.world, self.index
        onboard = w.onboard_state(i)
        fw = getattr(w, "fw", None)
        over_idle = bool(fw is not None and np.any(fw[i, kfw.F_M:kfw.F_M + 4] > self.param("powerDist.idleThrust")))
        streaming = self._stream_t is not None
        u = sv.Inputs(over_idle, self._body_acc(), streaming and onboard in ("watchdog_level", "watchdog_cut"),
                      streaming and onboard == "watchdog_cut", self.estop or bool(self.param("stabilizer.stop")),
                      onboard == "crashed")
        was_allowed = self.supervisor.motors_allowed
        self.supervisor.update(now, u)
        if was_allowed and not self.supervisor.motors_allowed:
            self.planner.disable() if self.supervisor.locked else self.planner.stop()
            self._cut_motors()
        self._hl_step(now)

    check_watchdogs = tick


__all__ = ["SimFirmware", "LOGS", "PARAMS", "LogInputs", "config_block"]
