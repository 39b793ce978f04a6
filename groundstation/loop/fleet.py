"""The fleet control loop: one fixed-rate tick for every drone, with an injected clock.

Each tick: read mocap -> estimate -> apply queued commands -> advance the state machine
-> control (vectorised over drones) -> send setpoints through the drivers -> publish
pose, state and setpoint of every drone. Commands from the bus are queued by other
threads and applied at the start of the next tick, all of them in one batch (emergency
stops first, then the other commands in turns by origin), so they take effect within one
tick. Every command carries its source; `authority` (loop/authority.py) decides between
sources, and every path passes the `path_checks` (e.g. the geofence) before it is accepted.
The loop knows drones only through `drivers.base.Driver` and `PoseSource`.
"""
from __future__ import annotations

import gc
import logging
import math
import queue
import sys
import threading
import time
from collections import deque
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

from drivers.base import Driver, DriverGroup, Pose, PoseArrays, PoseSource, TelemetryTable
from groundstation.bus import messages as msg
from groundstation.bus.tick_encoder import SETPOINT_KINDS, TickEncoder
from groundstation.control.config import ControlConfig
from groundstation.control.controller import AttitudeCommand, FleetController
from groundstation.control.estimator import Estimate, FleetEstimator, yaw_from_quaternion
from groundstation.core.errors import UserError
from groundstation.loop.authority import Authority
from groundstation.loop.clock import Clock
from groundstation.loop.config import LoopConfig
from groundstation.loop.phase import PhaseLock
from groundstation.loop.priority import LoopPriority
from groundstation.loop.samples import Samples
from groundstation.loop.statemachine import AIRBORNE, FleetStates, State, TransitionError, next_state
from groundstation.loop.telemetry import TelemetryPublisher, TickSnapshot

log = logging.getLogger(__name__)

LANDED_HEIGHT = 0.06  # m: below this at the end of a landing, the motors are cut
UNLINKED = frozenset({State.DISCONNECTED, State.LOST})
ARRIVING = frozenset({State.TAKING_OFF, State.FLYING})  # a path done: hovering
ONBOARD_FAULTS = frozenset({"crashed", "motor_fault"})  # the firmware's: the fleet stops the motors
PATH_EVENTS = ARRIVING | {State.LANDING}  # the states in which a path done is an event
NONE, STOP, ATTITUDE, VELOCITY = (SETPOINT_KINDS.index(k) for k in ("none", "stop", "attitude", "velocity"))
Publish = Callable[[str, Any], None]  # (key, message)
Planner = Callable[[np.ndarray, np.ndarray], np.ndarray]  # (start(3,), goal(3,)) -> waypoints (k,3)
# (drone index, waypoints (k, 3), purpose, source) -> why the path is refused, or None
PathCheck = Callable[[int, np.ndarray, str, str], "str | None"]
Done = Callable[[msg.Reply], None]
COMMANDS_PER_TICK = 64  # queued commands applied per tick beyond the emergency stops (the rest next tick)
GIL_SWITCH_INTERVAL = 0.0005  # s (Python's default 5 ms is half a tick: the telemetry thread could hold it that long)
COMMAND_BUDGET_S = 0.002  # and no more than this long on them once every origin had its turn


@njit("void(float64[:], float64[:, :], float64[:, :], boolean[:], float64[:], float64[:, :], float64[:, :], boolean[:])",
      cache=True, error_model="numpy")
def merge_poses(t_src, pos, quat, seen, last_t, quats, meas, fresh):
    """A pose source's arrays (row i: drone i) into the loop's: fresh[i] = seen and newer than
    last_t[i]; where fresh, meas[i] = pos[i] and quats / last_t take the frame's; NaN elsewhere."""
    for i in range(fresh.shape[0]):
        f = seen[i] and t_src[i] > last_t[i]
        fresh[i] = f
        if f:
            last_t[i] = t_src[i]
            for a in range(3):
                meas[i, a] = pos[i, a]
            for a in range(4):
                quats[i, a] = quat[i, a]
        else:
            for a in range(3):
                meas[i, a] = np.nan


@njit("void(int8[:], int8[:], float64[:], float64[:], float64[:], float64[:], float64[:, :], int8[:], float64[:, :], "
      "float64[:, :])", cache=True, error_model="numpy")
def setpoint_columns(codes, kind_of, roll, pitch, yaw_rate, thrust, velocity, kinds, attitude, velocity_out):
    """A snapshot's setpoint columns: kinds[i] = kind_of[codes[i]]; the attitude (roll, pitch, yaw
    rate, thrust) and velocity setpoints times 1 where that is drone i's kind, times 0 elsewhere."""
    for i in range(codes.shape[0]):
        k = kind_of[codes[i]]
        kinds[i] = k
        a = 1.0 if k == ATTITUDE else 0.0
        attitude[i, 0] = roll[i] * a
        attitude[i, 1] = pitch[i] * a
        attitude[i, 2] = yaw_rate[i] * a
        attitude[i, 3] = thrust[i] * a
        v = 1.0 if k == VELOCITY else 0.0
        for c in range(3):
            velocity_out[i, c] = velocity[i, c] * v


@dataclass
class Queued:
    """A command waiting for the next tick: `action` runs in the loop thread, `done(reply)` after."""

    action: Callable[[], msg.Reply]
    done: Done
    origin: str = ""  # who sent it (a bus session's id); commands of one origin take turns with others'
    urgent: bool = False  # an emergency stop: applied before everything else


def straight_line(start: np.ndarray, goal: np.ndarray) -> np.ndarray:
    return np.stack([start, goal])


@dataclass
class TickStats:
    """Wall-clock cost of each tick's work (s), and deadlines missed in wall-clock mode."""

    durations: Samples = field(default_factory=Samples)  # wall-clock cost of the last ticks (one minute at 100 Hz)
    missed: int = 0
    # wall-paced: per tick with a new mocap frame, the time from the oldest new frame's arrival to
    # the setpoints that answer it leaving the drivers (s)
    mocap_latency: Samples = field(default_factory=Samples)

    def p99_ms(self) -> float:
        """The tick p99 of the last minute (at 100 Hz; 0 before the first tick)."""
        return self.durations.percentile(99) * 1e3 if len(self.durations) else 0.0


class Fleet:
    """All drones of one station: state machines, estimator, controller, drivers."""

    def __init__(self, cfg: LoopConfig, drivers: dict[str, Driver], pose_source: PoseSource, clock: Clock,
                 publish: Publish, control: ControlConfig | None = None, planner: Planner = straight_line,
                 wall_deadlines: bool = False, group: DriverGroup | None = None) -> None:
        self.cfg = cfg
        self.names = [d.name for d in cfg.drones]
        self.index = {n: i for i, n in enumerate(self.names)}
        self.bodies = [d.mocap_body or d.name for d in cfg.drones]
        self.drivers = [drivers[n] for n in self.names]
        # the backend's batch fast path (drivers.base.DriverGroup), if it covers this fleet in order
        self.group = group if group is not None and list(group.names) == self.names else None
        self.pose_source = pose_source
        self.clock = clock
        self.publish = publish
        self.planner = planner
        self.keys_prefix = cfg.prefix
        n = len(self.names)
        self.dt = 1.0 / cfg.station.rate
        self.control = control or ControlConfig()
        self.controller = FleetController(n, self.control, [d.gains for d in cfg.drones], obstacles=cfg.arena.obstacles)
        self.estimator = FleetEstimator(self.names, self.control, self.dt)
        self.states = FleetStates([State.DISCONNECTED] * n)
        self.targets = np.array([d.start for d in cfg.drones], dtype=float)
        self.tasks = [""] * n
        self.last_pose_t = np.full(n, -np.inf)
        self.estimate: Estimate | None = None  # the latest tick's (None before the first tick)
        self.command: AttitudeCommand | None = None
        self._pending: queue.SimpleQueue[Queued] = queue.SimpleQueue()
        self._backlog: list[Queued] = []  # drained but not yet applied (over this tick's budget)
        self._urgent = threading.Event()  # set with an emergency stop: the loop wakes to apply it
        self.authority = Authority(self.names)
        self.path_checks: list[PathCheck] = []
        self._unlock = np.zeros(n, dtype=bool)  # send one zero-thrust setpoint first
        self._unlock_any = False  # some _unlock set (takeoff sets it): only then _send looks at it
        # per State code (in State order): the setpoint kind a drone in it gets; airborne: attitude,
        # or velocity in the onboard mode; emergency: stop
        self._kind_of = {onboard: np.array([(VELOCITY if onboard else ATTITUDE) if s in AIRBORNE else
                                            STOP if s == State.EMERGENCY else NONE for s in State], dtype=np.int8)
                         for onboard in (False, True)}
        self._stop_sent = np.zeros(n, dtype=int)
        self.stats = TickStats()
        self.wall_deadlines = wall_deadlines
        self.tick_count = 0
        self.priority = LoopPriority()  # the running loop's (groundstation.loop.priority)
        self.phase = PhaseLock(self.dt)  # ticks locked to the mocap frames when paced (loop/phase.py)
        self.newest_arrival = -math.inf  # station time the newest mocap frame read so far arrived
        self.listeners: list[Callable[["Fleet"], None]] = []  # e.g. the group system, failsafes
        self.preflight: Callable[[int], list[str]] | None = None  # real drones: problems that forbid take-off
        self.alerts: deque[msg.Alert] = deque(maxlen=10000)  # the latest; all of them are on the bus and recorded
        from groundstation.bus.keys import Keys
        self.keys = Keys(cfg.prefix)
        self.pose_keys = [self.keys.pose(nm) for nm in self.names]
        self.state_keys = [self.keys.state(nm) for nm in self.names]
        self.setpoint_keys = [self.keys.setpoint(nm) for nm in self.names]
        self._encoder = TickEncoder(self.names, [d.uri for d in cfg.drones], self.bodies)
        rate = cfg.station.drone_telemetry_rate
        self.telemetry_every = max(1, round(cfg.station.rate / rate)) if rate > 0 else 1  # per-drone keys every k-th tick
        self.quats = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
        self._rows_of: tuple[Any, np.ndarray | None] = (None, None)  # (pose source, its row per drone)
        self._rows_identity = False  # that source's rows are this fleet's, in order
        self.telemetry = self._read_telemetry()

        def publish_each(keys: list[str], payloads: list[bytes]) -> None:
            for k, p in zip(keys, payloads):
                publish(k, p)

        # batch fast path when the sink offers one (the station's Outbox does)
        self.publish_many: Callable[[list[str], list[bytes]], None] = getattr(publish, "put_many", None) or publish_each
        # inline; a station paced by the wall clock replaces it by its telemetry process (same surface)
        self.telemetry_out: Any = TelemetryPublisher(
            self._encoder, self.publish_many, self.keys.fleet_telemetry, self.pose_keys, self.state_keys,
            self.setpoint_keys, every=self.telemetry_every)

    # ---- connection -----------------------------------------------------------------------
    def connect_all(self, timeout: float = 10.0) -> None:
        for i, d in enumerate(self.drivers):
            d.connect(timeout)
            self._transition(i, "connected")

    def disconnect_all(self) -> None:
        for i, d in enumerate(self.drivers):
            try:
                d.disconnect()
            except Exception as exc:  # never let one bad link keep the others connected
                log.warning("%s: disconnect failed: %s", self.names[i], exc)

    # ---- commands (queued from any thread, applied in the loop thread) ---------------------
    def submit(self, action: Callable[[], msg.Reply], timeout: float = 2.0, urgent: bool = False) -> msg.Reply:
        """Run `action` in the loop thread at the next tick and wait for its reply."""
        fut: Future = Future()
        self.enqueue(action, fut.set_result, urgent=urgent)
        try:
            return fut.result(timeout=timeout)
        except TimeoutError:
            return msg.Reply(ok=False, message=f"station loop did not answer within {timeout:g} s")

    def enqueue(self, action: Callable[[], msg.Reply], done: Done, origin: str = "", urgent: bool = False) -> None:
        """Queue `action` for the next tick without waiting (any thread); `done(reply)` is
        called in the loop thread once it ran. Urgent ones (emergency stops) go first and wake
        a loop that is waiting for its next tick: they are applied at once, not a tick later."""
        self._pending.put(Queued(action, done, origin, urgent))
        if urgent:
            self._urgent.set()

    def _drain(self) -> list[Queued]:
        """Everything queued so far, after the backlog; the urgent ones run here and now."""
        self._urgent.clear()  # before draining: a stop queued meanwhile sets it again and is not missed
        batch = self._backlog
        while True:
            try:
                batch.append(self._pending.get_nowait())
            except queue.Empty:
                break
        rest = [q for q in batch if not q.urgent]
        for q in batch:
            if q.urgent:
                q.done(self._run_command(q.action))
        self._backlog = rest
        return rest

    def apply_urgent(self) -> None:
        """Apply the queued emergency stops now (loop thread, between ticks); the rest wait for the tick."""
        self._drain()

    def _apply_pending(self) -> None:
        """This tick's commands: every urgent one, then the others taking turns by origin, one
        each, then more in turn up to COMMANDS_PER_TICK or COMMAND_BUDGET_S (a flood from one
        origin delays another's commands by one tick at most and never the loop's deadline)."""
        batch = self._drain()
        if not batch:
            return
        lanes: dict[str, deque[Queued]] = {}
        for q in batch:
            lanes.setdefault(q.origin, deque()).append(q)
        t0, count = time.perf_counter(), 0
        budget = COMMAND_BUDGET_S if self.clock.realtime else float("inf")  # lockstep: deterministic
        first_round = True
        while lanes:
            for origin in list(lanes):
                q = lanes[origin].popleft()
                if not lanes[origin]:
                    del lanes[origin]
                q.done(self._run_command(q.action))
                count += 1
                if not first_round and (count >= COMMANDS_PER_TICK or time.perf_counter() - t0 > budget):
                    break
            first_round = False
            if count >= COMMANDS_PER_TICK or time.perf_counter() - t0 > budget:
                break
        self._backlog = [q for lane in lanes.values() for q in lane]

    @staticmethod
    def _run_command(action: Callable[[], msg.Reply]) -> msg.Reply:
        try:
            return action()
        except (UserError, TransitionError) as exc:
            return msg.Reply(ok=False, message=str(exc))
        except Exception as exc:  # a bug in one command must not stop the loop
            log.exception("command failed")
            return msg.Reply(ok=False, message=f"internal error: {exc}")

    def drone_index(self, name: str) -> int:
        i = self.index.get(name)
        if i is None:
            raise UserError(f"unknown drone {name!r} (known: {', '.join(self.names)})")
        return i

    # ---- commands to one drone (loop thread); each carries its source (loop/authority.py) --
    def _authorize(self, i: int, source: str) -> None:
        refusal = self.authority.refusal(i, source)
        if refusal is not None:
            raise UserError(str(refusal))

    def path_refused(self, i: int, waypoints: np.ndarray, purpose: str, source: str) -> str | None:
        """Why `path_checks` refuse this path for drone i (None: every check accepts it)."""
        for check in self.path_checks:
            reason = check(i, waypoints, purpose, source)
            if reason:
                return reason
        return None

    def takeoff(self, i: int, height: float | None = None, *, source: str = "operator") -> msg.Reply:
        self._authorize(i, source)
        if height is not None and (isinstance(height, bool) or not isinstance(height, (int, float))):
            raise UserError(f"takeoff height must be a number of metres, got {height!r}")
        h = self.cfg.station.takeoff_height if height is None else float(height)
        if not 0.1 <= h <= self.cfg.ceiling - 0.1:
            raise UserError(f"takeoff height {h} m is outside 0.1..{self.cfg.ceiling - 0.1:g} m")
        if self.states[i] == State.IDLE and self.preflight is not None:
            problems = self.preflight(i)
            if problems:
                raise UserError(f"{self.names[i]}: pre-flight check failed: {'; '.join(problems)}")
        p = self.position(i)
        goal = np.array([p[0], p[1], h])
        reason = self.path_refused(i, np.stack([p, goal]), "takeoff", source)  # e.g. above the geofence
        if reason:
            raise UserError(f"{self.names[i]}: takeoff to {h:.2f} m refused: {reason}")
        self._transition(i, "takeoff")
        self._set_path(i, np.stack([p, goal]), self.cfg.station.takeoff_speed, "takeoff")
        self._unlock[i] = True
        self._unlock_any = True
        self.authority.take(i, source)
        return msg.Reply(True, f"{self.names[i]} taking off to {h:.2f} m")

    def land(self, i: int, *, source: str = "operator", at: ArrayLike | None = None) -> msg.Reply:
        """Land drone i straight down; with `at` (x, y, z), first along the planner's path to `at`
        (e.g. a spot clear of a drone lying below, safety.landing), then straight down there."""
        self._authorize(i, source)
        if at is None:
            self._transition(i, "land")
            p = self.position(i)
            goal = np.array([p[0], p[1], 0.0])
            self._set_path(i, np.stack([p, goal]), self.cfg.station.landing_speed, "land")
            self.authority.take(i, source)
            return msg.Reply(True, f"{self.names[i]} landing")
        next_state(self.states[i], "land")  # refused before anything changes
        spot = self.check_position(at)
        wps = np.asarray(self.planner(self.position(i), spot), dtype=float)
        reason = self.path_refused(i, wps, "landing", source)
        if reason:
            raise UserError(f"{self.names[i]}: landing at {np.round(spot, 2).tolist()} refused: {reason}")
        self._transition(i, "land")
        down = np.array([wps[-1, 0], wps[-1, 1], 0.0])
        self._set_path(i, np.vstack([wps, down]), self.cfg.station.landing_speed, "land")
        self.authority.take(i, source)
        return msg.Reply(True, f"{self.names[i]} landing at {np.round(down[:2], 2).tolist()}")

    def goto(self, i: int, position: ArrayLike, yaw: float = 0.0, task: str = "", *,
             source: str = "operator") -> msg.Reply:
        self._authorize(i, source)
        goal = self.check_position(position)
        if self.states[i] not in (State.HOVERING, State.FLYING):
            raise TransitionError(f"cannot goto while {self.states[i].value} (take off first)")
        start = self.position(i)
        waypoints = self.planner(start, goal)
        reason = self.path_refused(i, waypoints, "goto", source)
        if reason:
            raise UserError(f"{self.names[i]}: goto {np.round(goal, 2).tolist()} refused: {reason}")
        self._transition(i, "goto")
        self._set_path(i, waypoints, None, "goto")
        self.tasks[i] = task
        self.authority.take(i, source)
        return msg.Reply(True, f"{self.names[i]} flying to {np.round(goal, 2).tolist()}",
                         {"waypoints": np.round(waypoints, 3).tolist()})

    def fly_path(self, i: int, waypoints: np.ndarray, task: str = "", *, source: str = "operator") -> msg.Reply:
        """Fly a path planned elsewhere (the group system, a failsafe), last waypoint = goal."""
        self._authorize(i, source)
        wps = np.asarray(waypoints, dtype=float)
        self.check_position(wps[-1])
        if self.states[i] not in (State.HOVERING, State.FLYING):
            raise TransitionError(f"cannot fly a path while {self.states[i].value} (take off first)")
        reason = self.path_refused(i, wps, task or "path", source)
        if reason:
            raise UserError(f"{self.names[i]}: {task or 'path'} refused: {reason}")
        self._transition(i, "goto")
        self._set_path(i, wps, None, task or "path")
        self.tasks[i] = task
        self.authority.take(i, source)
        return msg.Reply(True, f"{self.names[i]} flying a {len(waypoints)}-point path")

    def hover(self, i: int, *, source: str = "operator") -> msg.Reply:
        self._authorize(i, source)
        self._transition(i, "hover")
        self._hold(i, self.position(i))
        self.authority.take(i, source)
        return msg.Reply(True, f"{self.names[i]} holding position")

    def estop(self, i: int, *, source: str = "estop") -> msg.Reply:
        """Emergency stop: motors off at once (this tick), state emergency. Always accepted;
        the drone stays held by `estop` until an operator `reset`."""
        if self.states[i] in (State.DISCONNECTED, State.LOST):
            return msg.Reply(True, f"{self.names[i]} not connected; nothing to stop")
        if self.states[i] != State.EMERGENCY:
            self._transition(i, "estop")
        self.drivers[i].stop()
        self.controller.set_idle(i)
        self._stop_sent[i] = 0
        self.authority.take(i, "estop")
        self.alert(i, "estop", "emergency stop: motors off" + ("" if source == "estop" else f" ({source})"), "critical")
        return msg.Reply(True, f"{self.names[i]} motors stopped")

    def reset(self, i: int, *, source: str = "operator") -> msg.Reply:
        """After an emergency stop: idle again, and nobody holds the drone. On a drone standing
        idle that a failsafe landed and still holds, the operator's reset clears the hold (it
        was checked: a new battery, a cleared fault) so it may fly again."""
        holder = self.authority.holder(i)
        if self.states[i] == State.IDLE and holder is not None and holder.startswith("failsafe:"):
            self.authority.clear(i)
            return msg.Reply(True, f"{self.names[i]} released from {holder}: may fly again")
        self._transition(i, "reset")
        self.authority.clear(i)
        return msg.Reply(True, f"{self.names[i]} reset to idle")

    def release(self, i: int, *, source: str = "operator") -> msg.Reply:
        """`source` gives the drone back: it holds where it is and whoever may takes it (the
        mission's pool takes airborne drones back)."""
        holder = self.authority.holder(i)
        if holder != source:
            raise UserError(f"{self.names[i]} is not held by {source} (held by {holder or 'nobody'})")
        self.authority.release(i, source)
        return msg.Reply(True, f"{self.names[i]} released by {source}")

    def check_position(self, position: Any) -> np.ndarray:
        """A goal from outside: 3 finite numbers inside the arena and its ceiling, not in an obstacle."""
        p = np.asarray(position, dtype=float).ravel() if msg.finite(list(np.ravel(position))) else None
        if p is None or p.shape != (3,):
            raise UserError(f"position must be 3 finite numbers [x, y, z], got {position!r}")
        a = self.cfg.arena
        size = np.array(list(a.size[:2]) + [self.cfg.ceiling])
        if np.any(p[:2] < 0) or np.any(p > size) or p[2] < 0.1:
            raise UserError(f"position {p.tolist()} is outside the arena "
                            f"(x, y within {size[:2].tolist()}, z within 0.1..{size[2]:g} m)")
        if a.in_obstacle(p[: a.dim]):
            raise UserError(f"position {p.tolist()} is inside an obstacle")
        return p

    # ---- internals ------------------------------------------------------------------------
    def _transition(self, i: int, event: str) -> None:
        new = next_state(self.states[i], event)
        self.states[i] = new

    def position(self, i: int) -> np.ndarray:
        """Drone i's position (m): its estimate when valid, else where it was last sent."""
        if self.estimate is not None and self.estimate.valid[i]:
            return np.array(self.estimate.position[i], dtype=float)
        return self.targets[i].copy()

    def _set_path(self, i: int, waypoints: np.ndarray, speed: float | None, purpose: str) -> None:
        speeds = None if speed is None else np.full(len(waypoints) - 1, speed)
        self.controller.set_path(i, waypoints, speeds)
        self.targets[i] = waypoints[-1]
        sp = self.controller.path_speeds(i) if hasattr(self.controller, "path_speeds") else speeds
        self.publish(self.keys.path(self.names[i]), msg.Path(
            t=self.clock.now(), name=self.names[i], waypoints=np.round(waypoints, 4).tolist(),
            speeds=[] if sp is None else np.round(np.asarray(sp, dtype=float), 4).tolist(), purpose=purpose))

    def _hold(self, i: int, p: np.ndarray) -> None:
        self.controller.set_hold(i, p, 0.0)
        self.targets[i] = p

    def alert(self, i: int | None, kind: str, text: str, severity: str = "warning") -> None:
        name = self.names[i] if i is not None else ""
        a = msg.Alert(t=self.clock.now(), drone=name, kind=kind, text=text, severity=severity)  # type: ignore[arg-type]
        self.alerts.append(a)
        log.log(logging.INFO if severity == "info" else logging.WARNING, "%s %s: %s", name or "fleet", kind, text)
        self.publish(self.keys.alerts, a)

    # ---- the tick -------------------------------------------------------------------------
    def tick(self) -> None:
        wall0 = time.perf_counter()
        t = self.clock.now()
        meas, fresh = self._read_poses()
        yaws = np.where(fresh, yaw_from_quaternion(self.quats), np.nan)
        self.estimate = est = self.estimator.update(t, meas, yaws)
        self.telemetry = self._read_telemetry()
        self._apply_pending()
        self._advance_states(est)
        for listener in self.listeners:
            listener(self)
        if self._urgent.is_set():  # an emergency stop that came in during this tick goes out with it
            self.apply_urgent()
        active = self.states.mask(AIRBORNE)
        self.command = cmd = self.controller.step(self.dt, est, active)
        self._send(cmd, active, est)
        if self.clock.realtime and np.count_nonzero(fresh):  # from the oldest new frame's arrival
            delay = getattr(self.pose_source, "arrival_delay", 0.0)
            arrived = float(self.last_pose_t[fresh].min()) + delay
            self.stats.mocap_latency.append(time.monotonic() - self.clock.wall_of(arrived))
            self.newest_arrival = float(self.last_pose_t[fresh].max()) + delay
        self._publish_tick(t, est, cmd, active)
        self.tick_count += 1
        self.stats.durations.append(time.perf_counter() - wall0)

    def _pose_rows(self) -> np.ndarray | None:
        """Row of each drone's body in the pose source's arrays, if it offers them (and has every body)."""
        src = self.pose_source
        if self._rows_of[0] is not src:
            names = list(src.names) if isinstance(src, PoseArrays) else []
            rows = np.array([names.index(b) for b in self.bodies]) if all(b in names for b in self.bodies) else None
            self._rows_of = (src, rows)
            self._rows_identity = rows is not None and names == self.bodies
        return self._rows_of[1]

    def _read_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """New mocap positions (n, 3) (NaN where none) and which drones got one; quaternions and
        pose times are kept in `quats` / `last_pose_t`."""
        n = len(self.names)
        rows = self._pose_rows()  # only for a source with the array fast path (drivers.base.PoseArrays)
        arrays: Callable[[], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] | None = getattr(
            self.pose_source, "arrays", None)  # not isinstance: a protocol check costs ~20 us per tick
        if rows is not None and arrays is not None and self._rows_identity:  # no row lookups: one compiled call
            meas, fresh = np.empty((n, 3)), np.empty(n, dtype=bool)
            merge_poses(*arrays(), self.last_pose_t, self.quats, meas, fresh)
            return meas, fresh
        meas = np.full((n, 3), np.nan)
        if rows is not None and arrays is not None:
            t_src, pos, quat, seen = arrays()
            t = t_src[rows]
            fresh = seen[rows] & (t > self.last_pose_t)
            meas[fresh] = pos[rows][fresh]
            self.quats[fresh] = quat[rows][fresh]
            self.last_pose_t[fresh] = t[fresh]
            return meas, fresh
        poses = self.pose_source.latest()
        fresh = np.zeros(n, dtype=bool)
        for i, body in enumerate(self.bodies):
            pose = poses.get(body)
            if pose is not None and pose.t > self.last_pose_t[i]:
                self.last_pose_t[i] = pose.t
                meas[i] = pose.position
                self.quats[i] = pose.quaternion
                fresh[i] = True
        return meas, fresh

    def _read_telemetry(self) -> TelemetryTable:
        if self.group is not None:
            return self.group.telemetry_table()
        return TelemetryTable.of([d.telemetry() for d in self.drivers])

    def _advance_states(self, est: Estimate) -> None:
        """The state machine's automatic events (link lost / back, an onboard fault, a path done),
        found for the whole fleet with array masks; the Python below runs only for drones with one.
        Integer checks first: with every link up, no drone lost and no onboard fault reported
        (the usual tick) only a path done can be an event, and only for a drone taking off,
        flying or landing."""
        tel, st = self.telemetry, self.states
        if (st.count(State.LOST) == 0 and np.count_nonzero(tel.connected) == len(st) and (
                not st.count(AIRBORNE) or ("crashed" not in tel.onboard_state and "motor_fault" not in tel.onboard_state))):
            if st.count(PATH_EVENTS):
                self._paths_done(est)
            return
        linked = ~st.mask(UNLINKED)
        lost = linked & ~tel.connected
        back = st.mask(State.LOST) & tel.connected
        onboard_fault = np.array([o in ONBOARD_FAULTS for o in tel.onboard_state]) & st.mask(AIRBORNE) & ~lost
        done = self.controller.path_done() & ~(lost | back | onboard_fault)
        for i in (lost | back | onboard_fault).nonzero()[0].tolist():
            s = st[i]
            if lost[i]:
                st[i] = next_state(s, "link_lost")
                self.controller.set_idle(i)
                self.alert(i, "link_lost", "radio link lost: no commands are sent until it is back", "critical")
            elif back[i]:
                st[i] = next_state(s, "reconnected")  # never resumes old commands
                self.controller.set_idle(i)
                self.alert(i, "reconnected", "link back; drone idle, old commands dropped", "info")
            else:
                st[i] = next_state(s, "estop")
                self.drivers[i].stop()
                self.controller.set_idle(i)
                self.authority.take(i, "estop")
                state = tel.onboard_state[i]
                self.alert(i, state, f"drone reports {state}: motors stopped", "critical")
        self._paths_done(est, done)

    def _paths_done(self, est: Estimate, done: np.ndarray | None = None) -> None:
        """The events of drones whose path is done (`done`: the controller's path_done, less the
        drones that had another event this tick): taking off or flying -> hovering, landing
        (and low) -> idle."""
        st = self.states
        if done is None:
            done = self.controller.path_done()
        due = st.mask(ARRIVING)
        if st.count(State.LANDING):
            with np.errstate(invalid="ignore"):
                due |= st.mask(State.LANDING) & (est.position[:, 2] < LANDED_HEIGHT)
        for i in (done & due).nonzero()[0].tolist():
            s = st[i]
            if s == State.TAKING_OFF:
                st[i] = next_state(s, "airborne")
                self._hold(i, self.targets[i])
            elif s == State.FLYING:
                st[i] = next_state(s, "arrived")
                self._hold(i, self.targets[i])
            else:
                st[i] = next_state(s, "landed")
                self.controller.set_idle(i)
                self.drivers[i].stop()
                self.tasks[i] = ""

    def _send(self, cmd: AttitudeCommand, active: np.ndarray, est: Estimate) -> None:
        if self._unlock_any:
            unlock = active & self._unlock
            rows = unlock.nonzero()[0]  # thrust lock: a zero setpoint comes first
            if self.group is not None and len(rows):
                self.group.send_attitudes(rows, np.zeros((len(rows), 4)))  # a fleet's take-off: one batch
            else:
                for i in rows:
                    self.drivers[i].send_attitude(0.0, 0.0, 0.0, 0.0)
            self._unlock[unlock] = False
            self._unlock_any = bool(self._unlock.any())
            go = (active & ~unlock).nonzero()[0]
        else:
            go = active.nonzero()[0]
        if self.control.mode == "onboard":
            for i in go:  # the onboard controller needs the mocap pose in its estimator
                d = self.drivers[i]
                if est.valid[i]:
                    d.send_external_pose(Pose(t=self.last_pose_t[i], position=est.position[i], quaternion=self.quats[i]))
                d.send_velocity(cmd.velocity_setpoint[i], float(cmd.yaw_rate[i]))
        elif self.group is not None:
            if len(go):
                att = np.array((cmd.roll, cmd.pitch, cmd.yaw_rate, cmd.thrust), dtype=float).T  # (n, 4)
                self.group.send_attitudes(go, att if len(go) == len(att) else att[go])
        else:
            for i in go:
                self.drivers[i].send_attitude(float(cmd.roll[i]), float(cmd.pitch[i]), float(cmd.yaw_rate[i]),
                                              float(cmd.thrust[i]))
        if self.states.count(State.EMERGENCY):
            for k in (self.states.mask(State.EMERGENCY) & (self._stop_sent < 10)).nonzero()[0].tolist():
                self.drivers[k].stop()  # repeat a few times: a lost packet must not leave motors running
                self._stop_sent[k] += 1

    def _publish_tick(self, t: float, est: Estimate, cmd: AttitudeCommand, active: np.ndarray) -> None:
        """The tick's snapshot to the telemetry publisher (loop/telemetry.py): copies only; the
        encoding and publishing happen off the loop thread when it is paced. The setpoint kinds
        come from the state codes (`active` is this tick's airborne mask of the same codes)."""
        tel = self.telemetry
        codes = self.states.codes.copy()
        n = len(codes)
        kinds, attitude, velocity = np.empty(n, dtype=np.int8), np.empty((n, 4)), np.empty((n, 3))
        setpoint_columns(codes, self._kind_of[self.control.mode == "onboard"], cmd.roll, cmd.pitch, cmd.yaw_rate,
                         cmd.thrust, cmd.velocity_setpoint, kinds, attitude, velocity)
        self.telemetry_out.submit(TickSnapshot(
            t=t, valid=est.valid.copy(), position=est.position.copy(), velocity=est.velocity.copy(), yaw=est.yaw.copy(),
            quaternion=self.quats.copy(), pose_age=np.array(est.pose_age, dtype=float), states=codes,
            onboard=list(tel.onboard_state), battery_v=tel.battery_v, link_quality=tel.link_quality,
            connected=tel.connected, target=self.targets.copy(), cross_track_error=np.array(cmd.cross_track_error, dtype=float),
            tasks=list(self.tasks), kinds=kinds, attitude=attitude, velocity_setpoint=velocity))

    # ---- running --------------------------------------------------------------------------
    def run(self, until: Callable[["Fleet"], bool], max_time: float | None = None) -> None:
        """Tick at the configured rate until `until(fleet)` is true (checked every tick)."""
        gc.collect()
        gc.freeze()  # start-up objects leave the collector's scans: shorter, rarer pauses in the loop
        self.clock.resync()
        t_next = self.clock.now()
        t_end = None if max_time is None else t_next + max_time
        paced = self.clock.realtime  # lockstep sim runs flat out: never real-time priority
        switch = sys.getswitchinterval()
        if paced:  # the loop waits at most this long for the GIL another thread of the station holds
            sys.setswitchinterval(GIL_SWITCH_INTERVAL)
        with LoopPriority(self.cfg.station.priority if paced else "normal", self.dt if paced else None) as self.priority:
            try:
                self._ticks(until, t_next, t_end, max_time)
            finally:
                sys.setswitchinterval(switch)

    def _ticks(self, until: Callable[["Fleet"], bool], t_next: float, t_end: float | None, max_time: float | None) -> None:
        lock = self.phase if self.clock.realtime and self.cfg.station.mocap_sync else None
        while not until(self):
            self.priority.compute()
            t_tick = self.clock.now()
            self.tick()
            t_next += self.dt
            if lock is not None:  # the next tick a little nearer to just after the next mocap frame
                t_next += lock.shift(t_tick, self.newest_arrival)
            if self.wall_deadlines and self.clock.now() > t_next + self.dt:
                t_next = self.clock.now()  # far behind: skip ticks rather than burst to catch up
            while self.clock.sleep_until(t_next, self._urgent):
                self.apply_urgent()  # an emergency stop arrived while the loop waited
            self.stats.missed = self.clock.missed
            if t_end is not None and self.clock.now() >= t_end:
                raise UserError(f"fleet did not finish within {max_time:g} s of station time")

    @property
    def tick_keys(self) -> list[str]:
        """The bus keys every tick publishes on (pose, state, setpoint of every drone)."""
        return [self.keys.fleet_telemetry] + self.pose_keys + self.state_keys + self.setpoint_keys

    @property
    def airborne(self) -> np.ndarray:
        return self.states.mask(AIRBORNE)
