"""SimWorld: all simulated Crazyflies in one state array, advanced in lockstep with a SimClock.

The command inbox takes exactly what cflib would put on the wire (degrees, deg/s, uint16
thrust; see drivers/units.py) and decodes it as the firmware does. Packets sent between two
`advance` calls are queued and decoded in order at the current sim time (one compiled call
per tick). Radio faults (packet_loss, link_loss) drop packets here, so every client of the
world (SimDriver, the CRTP bridge) sees them.

Firmware choices (sim/firmware.py has the details): the thrust lock guards the RPYT
setpoint only, as in crtp_commander_rpyt.c (generic setpoints fly from boot); the watchdog
cut (2 s), a stop setpoint and an expired notify_setpoint_stop engage it again, and after a
watchdog cut every setpoint is refused until one zero-thrust RPYT packet re-arms the drone
(standing in for the reboot / re-arming the real supervisor wants).

Events (`drain_events`, `SimEvent.kind`): crash (floor faster than crash_speed, or two
drones closer than collision_distance), watchdog_level, watchdog_cut, setpoint_stop,
thrust_unlocked, thrust_refused, fault_injected, fault_cleared, mocap_dropout and
mocap_recovered (the last two from SimMocap).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from sim import kernel
from sim.config import FaultSpec, SimConfig
from sim.dynamics import NX, quat_to_euler
from sim.errors import SimError
from sim.faults import FaultSchedule, to_steps
from sim.firmware import (
    DEFAULT_GAINS,
    E_CRASH_DRONE,
    E_CRASH_FLOOR,
    E_NOTIFY_STOP,
    E_WD_CUT,
    E_WD_LEVEL,
    F_BIAS,
    F_EP,
    F_EV,
    F_GAIN,
    F_M,
    F_SOC,
    F_VBAT,
    I_CRASHED,
    I_CUTLOCK,
    I_EXT_FED,
    I_LOCKED,
    I_MODE,
    I_STATE,
    M_ATT,
    M_HOVER,
    M_NONE,
    M_POS,
    M_VEL,
    NF,
    NI,
    ONBOARD_NAMES,
    P_EXTPOSE,
    P_NOTIFY,
    P_STOP,
    R_REFUSED,
    R_UNLOCKED,
    S_LOCKED,
    STATE_NAMES,
    attitude_packets,
    inbox_flush,
    ocv,
    onboard_codes,
)
from sim.params import QuadParams

# mocap noise rows drawn at a time (frames x drones x 3): 256 frames of 100 drones were ~1.3 ms in
# one tick; 16 are ~0.1 ms. The same stream of numbers (one frame a tick consumes them in order).
NOISE_FRAMES = 16
_KERNEL_EVENTS = {E_CRASH_FLOOR: "crash", E_CRASH_DRONE: "crash", E_WD_LEVEL: "watchdog_level",
                  E_WD_CUT: "watchdog_cut", E_NOTIFY_STOP: "setpoint_stop"}


@dataclass(frozen=True)
class SimEvent:
    """Something the simulator noticed: t (sim s), drone name, kind, human text."""

    t: float
    drone: str
    kind: str
    text: str


def params_from_config(config: SimConfig) -> QuadParams:
    return QuadParams(extra_mass=config.extra_mass, drag=config.drag,
                      battery_capacity_mah=config.battery_capacity_mah, crash_speed=config.crash_speed)


class SimWorld:
    """n Crazyflies: physics (eq. 6-13, RK4) + firmware model, advanced by `advance(t)`."""

    def __init__(self, names: list[str], starts: np.ndarray, config: SimConfig | None = None,
                 seed: int | None = None, params: QuadParams | None = None) -> None:
        config = config or SimConfig()
        config.validate()
        self.names = list(names)
        n = len(self.names)
        if n == 0 or len(set(self.names)) != n:
            raise SimError("sim: drone names must be non-empty and unique")
        starts = np.asarray(starts, dtype=float)
        if starts.shape != (n, 3):
            raise SimError(f"sim: starts must be {n} x 3 positions, got shape {starts.shape}")
        if not np.all(np.isfinite(starts)) or np.any(starts[:, 2] < 0):
            raise SimError("sim: start positions must be finite and not below the floor (z >= 0)")
        self.params = params or params_from_config(config)
        self.params.validate()
        if n > 1:
            d = np.linalg.norm(starts[:, None] - starts[None], axis=-1) + np.eye(n) * 1e9
            if d.min() < self.params.collision_distance:
                raise SimError(f"sim: two drones start closer than {self.params.collision_distance} m")
        self.config = config
        self.n = n
        self._index = {name: i for i, name in enumerate(self.names)}
        self.rate = int(config.physics_rate)
        self.dt = 1.0 / self.rate
        self.k = 0
        self._flushes = 0  # inbox flushes so far (firmware state may change at each)
        self._status_key: tuple[int, int] | None = None
        self._status: tuple[list[float], list[str]] | None = None  # status() of _status_key
        self._status_codes = np.full(n, -1, dtype=np.int64)  # onboard_codes of _status_key
        self._status_names: list[str] = []  # their names (a new list only when a code changed)
        self._status_v = np.zeros(n)  # battery (V) at _status_key
        ss = np.random.SeedSequence(config.seed if seed is None else seed)
        rng_bias, self._rng_noise, self._rng_link = (np.random.default_rng(s) for s in ss.spawn(3))
        self.prm = self.params.as_array()
        self.x = np.zeros((n, NX))
        self.x[:, 0:3] = starts
        self.x[:, 9] = 1.0
        self.fw = np.zeros((n, NF))
        self.fwi = np.zeros((n, NI), dtype=np.int64)
        self.sp = np.zeros((n, 4))
        self.fw[:, F_EP:F_EP + 3] = starts
        self.fw[:, F_GAIN:F_GAIN + len(DEFAULT_GAINS)] = DEFAULT_GAINS
        self.fw[:, F_BIAS:F_BIAS + 3] = rng_bias.normal(0.0, self.params.accel_bias_std, (n, 3))
        self.fw[:, F_SOC] = config.battery_soc
        self.fw[:, F_VBAT] = ocv(config.battery_soc) - self.params.current_idle * self.params.battery_r_internal
        self.fwi[:, I_STATE] = S_LOCKED
        self.fwi[:, I_LOCKED] = 1
        self.fwi[:, I_MODE] = M_NONE
        nring = max(256, int(math.ceil((config.mocap_latency + 1.0) * config.mocap_rate)) + 16)
        self.ring = np.zeros((nring, n, 7))
        self.ring_step = np.full(nring, -1, dtype=np.int64)
        self.counters = np.zeros(3, dtype=np.int64)
        self._ev = np.zeros((64 + 16 * n, 4), dtype=np.int64)
        self._noise = np.zeros((0, n, 3))
        self._all_fed = False
        self._ext_sent = False
        self._mocap_rate = float(config.mocap_rate)
        self._record_frame()
        self.faults = FaultSchedule(n, grace=10 * self.rate)  # 10 s: the mocap asks about older frames
        self._active: set[int] = set()
        self._faults_until = 0
        self._events: list[SimEvent] = []
        self.link_down = np.zeros(n, dtype=bool)
        self.packet_loss = np.zeros(n)
        self._link_down = [False] * n
        self._loss = [0.0] * n
        # packets (row, mode, 7 values) in arrival order: one tuple each, or a (k, 9) array of k
        # packets from `send_setpoints`
        self._inbox: list[Sequence[float] | np.ndarray] = []
        self._inbox_blocks = 0  # how many of them are arrays
        self._radio_clean = True  # no link_loss or packet_loss fault now: every packet arrives
        self._link_any_down = False
        self.link_quality = np.ones(n)  # 1 - packet_loss
        self.motor_fault: np.ndarray = np.zeros(n, dtype=bool)
        self._health, self._drop, self._wind = self.faults.arrays(0)
        for f in config.faults:
            self.inject(f)

    # ---- time ----------------------------------------------------------------------------
    @property
    def t(self) -> float:
        return self.k * self.dt

    def index(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise SimError(f"sim: no drone named {name!r} (have: {', '.join(self.names)})") from None

    def advance(self, t: float) -> None:
        """Integrate physics and firmware up to sim time t (SimClock listener)."""
        target = int(math.floor(t * self.rate + 1e-6))
        self._flush()
        while self.k < target:
            if self.k >= self._faults_until:
                self._refresh_faults(self.k)
            end = min(target, self._faults_until)
            if not self._all_fed:  # self-fed estimators need one noise row per mocap frame
                nf = kernel.frames_between(self.k, end, self.rate, self.config.mocap_rate)
                if self.counters[kernel.C_NOISE] + nf > len(self._noise):
                    self._noise = self._rng_noise.normal(0.0, self.config.mocap_noise, (max(NOISE_FRAMES, nf), self.n, 3))
                    self.counters[kernel.C_NOISE] = 0
            nev = self._run_kernel(end - self.k)
            self.k = end
            if nev:
                self._collect_kernel_events(nev)
        if self.k >= self._faults_until:
            self._refresh_faults(self.k)

    def _run_kernel(self, steps: int) -> int:
        return kernel.run(self.x, self.fw, self.fwi, self.sp, self.prm, self._health, self._drop, self._wind,
                          self.k, steps, self.rate, self._mocap_rate, self.ring, self.ring_step,
                          self.counters, self._noise, self._ev)

    def warm_up(self) -> None:
        """Load the compiled physics and radio kernels (numba's cache) now, changing nothing: a
        paced loop's first physics step would load them in one tick (~25 ms, 3 missed deadlines)."""
        self._flush()
        self._run_kernel(0)
        inbox_flush(self.fw, self.fwi, self.sp, np.zeros((0, 9)), self.k, np.zeros(0, dtype=np.int64))

    def _record_frame(self) -> None:
        idx = self.counters[kernel.C_RING] % len(self.ring)
        self.ring_step[idx] = self.k
        self.ring[idx, :, 0:3] = self.x[:, 0:3]
        self.ring[idx, :, 3:7] = self.x[:, 6:10]
        self.counters[kernel.C_RING] += 1

    def _collect_kernel_events(self, nev: int) -> None:
        for c in range(min(int(nev), len(self._ev))):
            k, i, code, arg = (int(v) for v in self._ev[c])
            if code == E_CRASH_FLOOR:
                text = f"hit the floor at {arg / 1000:.2f} m/s: crashed, motors off"
            elif code == E_CRASH_DRONE:
                text = f"collided with {self.names[arg]}: crashed, motors off"
            elif code == E_WD_LEVEL:
                text = "no setpoint for 0.5 s: levelling out"
            elif code == E_WD_CUT:
                text = "no setpoint for 2 s: motors cut, thrust locked"
            else:
                text = "setpoint stream stopped (notify_setpoint_stop): motors off, thrust locked"
            self._events.append(SimEvent(k * self.dt, self.names[i], _KERNEL_EVENTS[code], text))

    # ---- faults --------------------------------------------------------------------------
    def inject(self, fault: FaultSpec) -> None:
        """Add a fault (from config or at run time); a start in the past means now."""
        fault.validate()
        i = self.index(fault.drone)
        if fault.at < self.t:
            fault = replace(fault, at=self.t, duration=fault.duration)
        self.faults.add(to_steps(fault, i, self.rate))
        self._refresh_faults(self.k)

    def _refresh_faults(self, step: int) -> None:
        active = {id(f): f for f in self.faults.active(step)}
        for f in self.faults.live:  # (every fault starting or ending now is live)
            key = id(f)
            if key in active and key not in self._active:
                s = f.spec
                dur = "" if math.isinf(s.duration) else f" for {s.duration:g} s"
                self._events.append(SimEvent(f.start * self.dt, s.drone, "fault_injected",
                                             f"{s.kind} (magnitude {s.magnitude:g}){dur}"))
            elif key in self._active and key not in active:
                self._events.append(SimEvent(f.end * self.dt, f.spec.drone, "fault_cleared", f"{f.spec.kind} over"))
        self._active = set(active)
        self._faults_until = self.faults.next_boundary(step)
        self._health, self._drop, self._wind = self.faults.arrays(step)
        self.link_down = np.zeros(self.n, dtype=bool)
        for f in active.values():
            if f.spec.kind == "link_loss":
                self.link_down[f.index] = True
        self.packet_loss = self.faults.magnitudes("packet_loss", step)
        self._link_down = self.link_down.tolist()  # plain lists: read per packet
        self._loss = self.packet_loss.tolist()
        self._link_any_down = any(self._link_down)
        self._radio_clean = not (self._link_any_down or any(p > 0.0 for p in self._loss))
        self.link_quality = 1.0 - self.packet_loss
        self.motor_fault = np.any(self._health < 1.0, axis=1)

    def mocap_dropout_at(self, step: int) -> np.ndarray:
        """Per-drone fraction of mocap frames lost at `step` (the mocap_dropout fault)."""
        return self.faults.magnitudes("mocap_dropout", step)

    def emit(self, drone: str, kind: str, text: str, t: float | None = None) -> None:
        self._events.append(SimEvent(self.t if t is None else t, drone, kind, text))

    def drain_events(self) -> list[SimEvent]:
        self._flush()
        out, self._events = self._events, []
        return out

    # ---- radio inbox (cflib units) -------------------------------------------------------
    # Packets are queued and decoded in arrival order by one compiled call (`_flush`) before
    # the next physics step or any read of firmware state: all arrive at the current sim time.
    def link_up(self, i: int) -> bool:
        return not self._link_down[i]

    def link_up_all(self) -> bool:
        """No drone's link is down (no link_loss fault active)."""
        return not self._link_any_down

    def _send(self, packet: tuple) -> bool:
        i = packet[0]
        if self._link_down[i]:
            return False
        p = self._loss[i]
        if p > 0.0 and self._rng_link.random() < p:
            return False
        self._inbox.append(packet)
        return True

    def _flush(self) -> None:
        if not self._inbox:
            return
        self._flushes += 1
        inbox, self._inbox = self._inbox, []
        blocks, self._inbox_blocks = self._inbox_blocks, 0
        if not blocks:
            packets = np.array(inbox, dtype=float)
        elif len(inbox) == 1:
            packets = inbox[0]  # type: ignore[assignment]  # one tick's batch: the usual case
        else:
            packets = np.concatenate([np.asarray(p, dtype=float).reshape(-1, 9) for p in inbox])
        ext, self._ext_sent = self._ext_sent, False
        results = np.zeros(len(packets), dtype=np.int64)
        flagged = inbox_flush(self.fw, self.fwi, self.sp, packets, self.k, results)
        if ext and not self._all_fed:
            self._all_fed = bool(self.fwi[:, I_EXT_FED].all())
        if flagged:
            for p in results.nonzero()[0]:
                name = self.names[int(packets[p, 0])]
                if results[p] == R_UNLOCKED:
                    self.emit(name, "thrust_unlocked", "zero-thrust setpoint received: thrust unlocked")
                elif results[p] == R_REFUSED:
                    self.emit(name, "thrust_refused", "thrust is locked: send one zero-thrust setpoint first")

    def send_setpoint(self, i: int, roll_deg: float, pitch_deg: float, yawrate_deg: float, thrust: int) -> bool:
        """cflib commander.send_setpoint: legacy RPYT (roll, pitch deg; yaw rate deg/s, CW positive;
        thrust uint16). Thrust stays locked until one zero-thrust packet; < 1000 counts as 0, cap 60000.
        Returns False when the radio lost the packet (packet_loss / link_loss faults)."""
        return self._send((i, M_ATT, roll_deg, pitch_deg, yawrate_deg, thrust, 0, 0, 0))

    def send_setpoints(self, rows: np.ndarray, rpyt: np.ndarray) -> np.ndarray:
        """`send_setpoint` for drones `rows` (k,) at once: rpyt (k, 4) roll, pitch (deg), yaw rate
        (deg/s), thrust (PWM). Returns which packets arrived (the radio faults act per packet)."""
        rows = np.asarray(rows, dtype=np.int64)
        rpyt = np.asarray(rpyt, dtype=float)
        if rows.ndim != 1 or rpyt.shape != (len(rows), 4):
            raise SimError(f"sim: send_setpoints needs rows (k,) and rpyt (k, 4), got {rows.shape} and {rpyt.shape}")
        if self._radio_clean:  # no radio fault: every packet arrives, no draws
            packets = np.empty((len(rows), 9))
            attitude_packets(rows, rpyt, packets)
            arrived = np.ones(len(rows), dtype=bool)
        else:
            arrived = ~np.asarray(self._link_down, dtype=bool)[rows]
            loss = self.packet_loss[rows]
            lossy = (arrived & (loss > 0.0)).nonzero()[0]
            if len(lossy):  # one draw per lossy packet, in row order, as `_send` draws them
                arrived[lossy] = self._rng_link.random(len(lossy)) >= loss[lossy]
            packets = np.empty((int(np.count_nonzero(arrived)), 9))
            attitude_packets(rows[arrived], rpyt[arrived], packets)
        if len(packets):
            self._inbox.append(packets)
            self._inbox_blocks += 1
        return arrived

    def send_velocity_world_setpoint(self, i: int, vx: float, vy: float, vz: float, yawrate_deg: float) -> bool:
        """Generic commander velocity-world packet: world vx, vy, vz (m/s), yaw rate (deg/s, CCW)."""
        return self._send((i, M_VEL, vx, vy, vz, yawrate_deg, 0, 0, 0))

    def send_hover_setpoint(self, i: int, vx: float, vy: float, yawrate_deg: float, z: float) -> bool:
        """Generic commander hover packet: body-frame vx, vy (m/s), yaw rate (deg/s, CCW), z (m)."""
        return self._send((i, M_HOVER, vx, vy, yawrate_deg, z, 0, 0, 0))

    def send_position_setpoint(self, i: int, x: float, y: float, z: float, yaw_deg: float) -> bool:
        """Generic commander position packet: world x, y, z (m), yaw (deg, CCW)."""
        return self._send((i, M_POS, x, y, z, yaw_deg, 0, 0, 0))

    def send_stop_setpoint(self, i: int) -> bool:
        """Motors off now; the sim also re-engages the thrust lock (zero-thrust packet to re-arm)."""
        return self._send((i, P_STOP, 0, 0, 0, 0, 0, 0, 0))

    def send_notify_setpoint_stop(self, i: int, remain_valid_ms: int = 0) -> bool:
        """commanderNotifySetpointsStop: the last setpoint stays valid remain_valid_ms, then the
        motors stop and thrust locks (no high-level commander is modelled to take over)."""
        return self._send((i, P_NOTIFY, remain_valid_ms, 0, 0, 0, 0, 0, 0))

    def send_extpose(self, i: int, x: float, y: float, z: float, qx: float, qy: float, qz: float, qw: float) -> bool:
        """cflib extpos.send_extpose: position into the onboard estimator (attitude is the IMU's)."""
        self._ext_sent = True
        return self._send((i, P_EXTPOSE, x, y, z, qx, qy, qz, qw))

    # ---- onboard settings (what the CRTP firmware's parameters change) -------------------
    def set_gain(self, i: int, gain: int, value: float) -> None:
        """Set controller gain `gain` (a `sim.firmware.G_*` index) of drone i, effective from the
        next firmware tick (the parameter write of `pid_attitude.roll_kp` and friends)."""
        self._flush()
        self.fw[i, F_GAIN + gain] = float(value)

    def gain(self, i: int, gain: int) -> float:
        return float(self.fw[i, F_GAIN + gain])

    def reset_estimator(self, i: int, position) -> None:
        """Kalman reset (`kalman.resetEstimation`): the onboard estimate restarts at `position`
        (`kalman.initialX/Y/Z`) at rest; external poses then pull it to the truth."""
        self._flush()
        self.fw[i, F_EP:F_EP + 3] = np.asarray(position, dtype=float)
        self.fw[i, F_EV:F_EV + 3] = 0.0

    def recover(self, i: int) -> bool:
        """Crash recovery (supervisor CMD_RECOVER_SYSTEM): a crashed drone lying level is usable
        again, motors off and thrust locked. False if it was not crashed."""
        self._flush()
        if not self.fwi[i, I_CRASHED]:
            return False
        self.fwi[i, I_CRASHED] = 0
        self.fwi[i, I_CUTLOCK] = 0
        self.fwi[i, I_LOCKED] = 1
        self.fwi[i, I_MODE] = M_NONE
        self.fwi[i, I_STATE] = S_LOCKED
        return True

    # ---- read-out ------------------------------------------------------------------------
    @property
    def positions(self) -> np.ndarray:
        return self.x[:, 0:3].copy()

    @property
    def velocities(self) -> np.ndarray:
        return self.x[:, 3:6].copy()

    @property
    def quaternions(self) -> np.ndarray:
        """(n, 4) body->world, (x, y, z, w)."""
        return self.x[:, 6:10].copy()

    @property
    def euler(self) -> np.ndarray:
        """(n, 3) ZYX roll, pitch, yaw (rad)."""
        return quat_to_euler(self.x[:, 6:10])

    @property
    def yaws(self) -> np.ndarray:
        return self.euler[:, 2]

    @property
    def omegas(self) -> np.ndarray:
        """(n, 3) body rates (rad/s)."""
        return self.x[:, 10:13].copy()

    @property
    def rotor_health(self) -> np.ndarray:
        """(n, 4) thrust fraction each rotor delivers now (1 healthy; the motor faults lower it)."""
        return self._health

    @property
    def rotor_speeds(self) -> np.ndarray:
        return self.x[:, 13:17].copy()

    @property
    def motor_pwm(self) -> np.ndarray:
        """(n, 4) motor commands M1..M4 after power distribution and battery compensation."""
        self._flush()
        return self.fw[:, F_M:F_M + 4].copy()

    @property
    def battery_v(self) -> np.ndarray:
        self._flush()
        return self.fw[:, F_VBAT].copy()

    def battery(self, i: int) -> float:
        self._flush()
        return float(self.fw[i, F_VBAT])

    @property
    def estimates(self) -> np.ndarray:
        """(n, 3) the onboard estimator's positions."""
        self._flush()
        return self.fw[:, F_EP:F_EP + 3].copy()

    @property
    def crashed(self) -> np.ndarray:
        self._flush()
        return self.fwi[:, I_CRASHED].astype(bool)

    def _read_status(self) -> None:
        """Battery and onboard states, once per physics step and inbox flush."""
        self._flush()
        key = (self.k, self._flushes)
        if self._status_key != key:
            self._status_key = key
            self._status = None
            if onboard_codes(self.fwi, self.motor_fault, self._status_codes):
                self._status_names = [ONBOARD_NAMES[c] for c in self._status_codes.tolist()]
            self._status_v = self.fw[:, F_VBAT].copy()

    def status(self) -> tuple[list[float], list[str]]:
        """Every drone's battery (V) and onboard state (`onboard_state` names) as Python lists,
        made once per physics step and inbox flush (all the sim drivers' telemetry of a tick).
        The lists are shared by every caller: read them, do not change them."""
        self._read_status()
        if self._status is None:
            self._status = (self._status_v.tolist(), self._status_names)
        return self._status

    def status_arrays(self) -> tuple[np.ndarray, list[str]]:
        """`status()` with the batteries as a new array (V), for readers of the whole fleet."""
        self._read_status()
        return self._status_v.copy(), self._status_names

    def onboard_state(self, i: int) -> str:
        """One of drivers.base.Telemetry's onboard_state strings."""
        self._flush()
        if self.fwi[i, I_CRASHED]:
            return "crashed"
        if self.motor_fault[i]:
            return "motor_fault"
        return STATE_NAMES[int(self.fwi[i, I_STATE])]
