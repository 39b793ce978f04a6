"""The ground-station process: backend + fleet loop + bus commands + recording.

`Station(cfg)` opens the bus, connects the drones, serves the command queryables and
records every message it publishes (and every command it answers) to MCAP.
`shutdown()` never leaves a drone flying without a controller: airborne drones are
landed under control (up to a timeout), then every motor is stopped.
"""
from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from groundstation.app.backend import Backend, build_backend
from groundstation.app.config import StationConfig
from groundstation.app.outbox import Outbox
from groundstation.app.telemetry_process import TelemetryProcess, mirror_endpoints
from groundstation.bus import messages as msg
from groundstation.bus.session import Bus
from groundstation.core.errors import UserError
from groundstation.interop.foxglove_schemas import translate
from groundstation.loop.fleet import Fleet
from groundstation.loop.statemachine import AIRBORNE, State
from groundstation.recording.recorder import McapRecorder, describe_os_error, folder_problem, recording_path
from groundstation.safety.landing import land_clear

if TYPE_CHECKING:  # imported late at run time: only stations that use them pay for them
    from groundstation.console.server import ConsoleServer
    from groundstation.mission.group_system import GroupSystem

log = logging.getLogger(__name__)
Respond = Callable[[msg.Reply], None]


class Station:
    def __init__(self, cfg: StationConfig, where: str = "config", *, bus: bool = True,
                 listen: list[str] | None = None, record: bool | None = None,
                 recording_dir: str | None = None, realtime: bool | None = None) -> None:
        self.cfg = cfg
        self.backend: Backend = build_backend(cfg, where, realtime=realtime)
        self.clock = self.backend.clock
        self.bus = Bus(cfg.bus, listen=listen) if bus else None
        self._listen = listen  # where the bus listens instead of `[bus] listen`
        self.outbox = Outbox(self.bus, self.clock.now)
        self.recording: Path | None = None
        self.fleet = Fleet(cfg.loop, self.backend.drivers, self.backend.poses, self.clock, self.outbox,
                           control=cfg.control, wall_deadlines=not self.backend.simulated, group=self.backend.group)
        from groundstation.planning import PlanningGrid, plan

        self.outbox.before_bus = lambda: self.fleet.priority.share()
        self.grid = PlanningGrid(cfg.arena, cfg.mission.planner)
        self.fleet.planner = lambda start, goal: plan(self.grid, start, goal, snap=self.grid.res * 2).waypoints
        self.group: GroupSystem | None = None  # once `enable_group_system` ran
        from groundstation.app.commands.fault import fault_handler

        self.handlers: dict[str, Callable[[msg.Command], msg.Reply]] = {
            "group": self._group_command, "fault": fault_handler(self)}
        self.failsafes: list = []
        self.telemetry_process: TelemetryProcess | None = None
        if self.clock.realtime and cfg.station.telemetry == "process":
            self._start_telemetry_process()
        if record if record is not None else cfg.recording.enabled:
            self.start_recording(recording_dir or cfg.recording.folder)
        self._closed = False
        self._last_clock_pub = -np.inf
        self._closers: list[Callable[[], None]] = []
        self.console: ConsoleServer | None = None
        self.stopped_by = ""  # "max_duration" when `run` stopped at the station's time limit

    # ---- the telemetry process -------------------------------------------------------------
    def _start_telemetry_process(self) -> None:
        """Encoding, recording and publishing of the tick's telemetry in a process of their own
        (app/telemetry_process.py); the fleet's inline publisher stays as its fallback."""
        f = self.fleet
        inline = f.telemetry_out
        keys = f.keys
        bus = dataclasses.replace(self.cfg.bus, listen=self._listen) if self._listen is not None else self.cfg.bus
        init = {"bus": bus if self.bus is not None else None, "tick_keys": f.tick_keys,
                "station_zid": self.bus.origin if self.bus is not None else "", "epoch_ns": self.outbox.epoch_ns,
                "names": f.names, "uris": [d.uri for d in self.cfg.drones], "bodies": f.bodies, "prefix": keys.prefix,
                "every": f.telemetry_every, "keys": {"fleet": keys.fleet_telemetry, "pose": f.pose_keys,
                                                     "state": f.state_keys, "setpoint": f.setpoint_keys}}
        if self.bus is not None and bus.mode == "peer" and not mirror_endpoints(bus.listen)[0]:
            log.info("telemetry inline: the station listens on no fixed port the telemetry process could connect to")
            return
        try:
            proc = TelemetryProcess(init, inline.submit, self._on_telemetry_event)
        except (RuntimeError, OSError) as exc:
            log.warning("telemetry inline (%s)", exc)
            return
        self.telemetry_process = f.telemetry_out = proc

    def _on_telemetry_event(self, event: tuple) -> None:
        """An event of the telemetry process (loop thread)."""
        if event[0] == "recording_failed":
            self._recording_failed(event[1])
        elif event[0] == "lagging":
            self.fleet.alert(None, "telemetry_lag", f"the telemetry process is {event[1]} ticks behind: telemetry and "
                             "the recording arrive late (fewer drones, a lower drone_telemetry_rate, or no Foxglove "
                             "view in the recording); nothing is dropped", "warning")
        elif event[0] == "died":
            had = self.outbox.recorder is not None
            self.outbox.recorder = None
            self.fleet.alert(None, "telemetry_process", f"{event[1]}; the loop publishes the telemetry itself from now on"
                             + (f"; the recording {self.recording} ends here (`groundstation recover` completes it)"
                                if had else ""), "critical")

    # ---- recording ------------------------------------------------------------------------
    def start_recording(self, folder: str) -> Path:
        if self.outbox.recorder is not None:
            return self.recording  # type: ignore[return-value]
        proc = self.telemetry_process
        if proc is not None and proc.dead is None:
            problem = folder_problem(folder)
            path = recording_path(folder) if problem is None else Path(folder)
            problem = problem or proc.start_recording(
                path, self.cfg.recording.flush_interval, self.outbox.epoch_s if self.cfg.recording.foxglove else None,
                self._known_keys())
            if problem:
                raise UserError(f"recording.folder {folder!r}: cannot write a recording there ({problem})")
            self.outbox.recorder = proc
            self.recording = path
            self.fleet.alert(None, "recording_started", f"recording to {path}", "info")
            return path
        try:
            path = recording_path(folder)
            rec = McapRecorder(path, self.fleet.keys, self.cfg.recording.flush_interval,
                               foxglove_offset=self.outbox.epoch_s if self.cfg.recording.foxglove else None,
                               view=translate, on_error=self._recording_failed)
        except OSError as exc:
            raise UserError(f"recording.folder {folder!r}: cannot write a recording there "
                            f"({describe_os_error(exc)})") from None
        rec.prepare(self._known_keys())  # channels and schemas before the first tick
        self.outbox.recorder = rec
        self.recording = path
        self.fleet.alert(None, "recording_started", f"recording to {path}", "info")
        return path

    def _recording_failed(self, reason: str) -> None:
        """The recorder's writer thread after a write error (disk full...): the loop stops handing it
        messages, the alert goes out from the loop thread; flight goes on as before."""
        self.outbox.recorder = None
        self.fleet.enqueue(lambda: self._recording_alert(f"{reason}; the fleet flies on without recording"),
                           lambda reply: None, origin="recorder")

    def _recording_alert(self, text: str) -> msg.Reply:
        self.fleet.alert(None, "recording_failed", text, "critical")
        return msg.Reply(True, text)

    def stop_recording(self) -> Path | None:
        rec, self.outbox.recorder = self.outbox.recorder, None
        if isinstance(rec, TelemetryProcess):
            if rec.stop_recording() is None:
                self.fleet.alert(None, "recording_stopped", f"recording stopped: {self.recording}", "info")
        elif isinstance(rec, McapRecorder):
            rec.close()
            if rec.failed is None:
                self.fleet.alert(None, "recording_stopped", f"recording stopped: {rec.path}", "info")
        return self.recording

    # ---- start / serve --------------------------------------------------------------------
    def start(self, connect_timeout: float = 10.0) -> None:
        from groundstation.planning import warm_up
        from groundstation.safety import install_failsafes

        self.fleet.connect_all(connect_timeout)
        if self.backend.world is not None:
            self.fleet.listeners.append(self._publish_sim_events)
        self.failsafes = install_failsafes(self, self.cfg.safety)
        from groundstation.bus.regions import ArenaPublisher

        self.fleet.listeners.append(ArenaPublisher(self.cfg, self.outbox))
        if not self.backend.simulated and self.backend.world is None:
            self.fleet.preflight = self._preflight
        if self.bus is not None:
            keys = self.fleet.keys
            self.bus.serve_deferred(f"{keys.prefix}/drone/*/cmd", msg.Command, self._on_drone_cmd, self._on_refused)
            self.bus.serve_deferred(keys.fleet_cmd, msg.Command, self._on_fleet_cmd, self._on_refused)
            self.bus.serve_deferred(keys.event_new, msg.EventRequest, self._on_event_new, self._on_refused)
            self.bus.declare_publishers(self._known_keys())  # not in the loop (~0.2 ms each)
            self.bus.alive_token()
        self.fleet.tick()  # the first tick: compiled kernels loaded, the connected fleet on the bus
        warm_up(self.grid)  # the planner's kernels too: a failsafe's first path must not stall a tick
        if self.backend.world is not None:
            self.backend.world.warm_up()  # and the simulator's: the first paced tick steps the physics

    def _known_keys(self) -> list[str]:
        k = self.fleet.keys
        return self.fleet.tick_keys + [k.alerts, k.clock, k.coverage]

    def _preflight(self, i: int) -> list[str]:
        """The pre-flight checklist of a real drone (battery, link, mocap body, estimator)."""
        from drivers.crazyflie import preflight_problems

        f = self.fleet
        name, d = f.names[i], f.drivers[i]
        converged = getattr(d, "estimator_converged", lambda: True)()
        return preflight_problems({name: f.telemetry[i]}, self.backend.poses.latest(), {name: f.bodies[i]},
                                  {name: converged}, now=self.clock.now())

    def start_console(self, host: str = "127.0.0.1", port: int = 0):
        """The operator console on this station's bus (in-process); returns the server (`.url`)."""
        if self.bus is None:
            raise UserError("the console needs the bus")
        from groundstation.console import start_console
        from groundstation.console.server import ConsoleOptions
        from groundstation.control.config import GAIN_FIELDS

        self.console = start_console(self.bus, host=host, port=port, options=ConsoleOptions(gain_fields=GAIN_FIELDS))
        self._closers.append(self.console.close)
        if self.outbox.recorder is not None:  # it started before this console listened: its recording state
            self.console.feed(self.fleet.keys.alerts, msg.encode(msg.Alert(
                t=self.clock.now(), drone="", kind="recording_started", text=f"recording to {self.recording}", severity="info")))
        return self.console

    # ---- group system ---------------------------------------------------------------------
    def enable_group_system(self, enabled: bool = True, progress: bool = True, offload: bool | None = None):
        """Attach the group system as a fleet listener; its coverage table is built here, before
        it flies. `offload`: decisions in a process of their own (default: when the loop is paced)."""
        if self.group is None:
            from groundstation.mission.group_system import GroupSystem

            self.group = GroupSystem(self.fleet, self.cfg.mission, self.outbox, seed=self.cfg.station.seed,
                                     progress=progress, offload=offload)
            self.group.warm_up()
            self.fleet.listeners.append(self.group)
        self.group.set_enabled(enabled)
        return self.group

    def _group_command(self, cmd: msg.Command) -> msg.Reply:
        on = cmd.args.get("enabled", True)
        if not isinstance(on, bool):
            raise UserError(f"group: 'enabled' must be true or false, got {on!r}")
        self.enable_group_system(on)
        handed = []
        if on:  # the operator's "group on" hands the drones it holds to the mission
            for i in self.fleet.authority.held_by("operator"):
                self.fleet.authority.release(i, "operator")
                handed.append(self.fleet.names[i])
        extra = f"; {', '.join(handed)} handed from the operator to the mission" if handed else ""
        return msg.Reply(True, f"group system {'enabled' if on else 'paused'}{extra}")

    def add_event(self, req: msg.EventRequest) -> msg.Reply:
        if self.group is None:
            raise UserError("the group system is not running (enable it: fleet command 'group')")
        eid = self.group.add_event(list(req.position), req.m, req.service)
        return msg.Reply(True, f"event {eid} queued", {"id": eid})

    def _on_event_new(self, req: msg.EventRequest, key: str, respond: Respond, origin: str) -> None:
        self._queue_command(key, req, lambda: self.add_event(req), respond, origin)

    def _publish_sim_events(self, fleet: Fleet) -> None:
        """What the simulated firmware and mocap report (crash, watchdog, dropout, faults) -> alerts."""
        events = self.backend.world.drain_events()
        if not events:
            return
        payloads = msg.encode_alerts([msg.Alert(t=float(ev.t), drone=ev.drone, kind=f"sim.{ev.kind}", text=ev.text,
                                                severity="critical" if ev.kind in ("crash", "watchdog_cut", "motor_failure")
                                                else "warning") for ev in events])
        self.outbox.put_many([fleet.keys.alerts] * len(payloads), payloads)  # e.g. 100 thrust unlocks at take-off

    def _record_command(self, key: str, request: Any, reply: msg.Reply) -> None:
        self.outbox.put_bytes(key, msg.encode(request))
        self.outbox.put_bytes(f"{key}/reply", msg.encode(reply))

    def _queue_command(self, key: str, request: Any, action: Callable[[], msg.Reply], respond: Respond,
                       origin: str, urgent: bool = False) -> None:
        """Hand a bus command to the loop without waiting (zenoh's thread returns at once); in the
        loop thread it runs, is recorded (request, then reply) and answered."""
        def done(reply: msg.Reply) -> None:
            self._record_command(key, request, reply)
            respond(reply)

        self.fleet.enqueue(action, done, origin=origin, urgent=urgent)

    def _on_refused(self, req: msg.RefusedRequest, key: str, respond: Respond, origin: str) -> None:
        """A request that could not be read: nothing runs; recorded and answered in turn like the others."""
        self._queue_command(key, req, lambda: msg.Reply(False, req.reason), respond, origin)

    def _on_drone_cmd(self, cmd: msg.Command, key: str, respond: Respond, origin: str) -> None:
        name = key.split("/")[-2]
        self._queue_command(key, cmd, lambda: self.drone_command(name, cmd), respond, origin,
                            urgent=cmd.action == "estop")

    def _on_fleet_cmd(self, cmd: msg.Command, key: str, respond: Respond, origin: str) -> None:
        self._queue_command(key, cmd, lambda: self.fleet_command(cmd), respond, origin, urgent=cmd.action == "estop")

    def drone_command(self, name: str, cmd: msg.Command, source: str = "operator") -> msg.Reply:
        """Apply one drone command (in the loop thread) as `source` (the bus: the operator)."""
        f = self.fleet
        i = f.drone_index(name)
        a = cmd.action
        if a == "takeoff":
            return f.takeoff(i, cmd.args.get("height"), source=source)
        if a == "land":  # clear of the drones on the floor (straight down when nothing is below)
            return msg.Reply(True, land_clear(f, i, source=source))
        if a == "goto":
            return f.goto(i, np.asarray(cmd.position, dtype=float) if cmd.position else cmd.position, cmd.yaw,
                          source=source)
        if a == "hover":
            return f.hover(i, source=source)
        if a == "estop":
            return f.estop(i, source=source)
        if a == "reset":
            return f.reset(i, source=source)
        if a == "release":
            return f.release(i, source=source)
        if a == "gains":
            return self._set_gains(i, cmd.gains)
        if a in self.handlers:
            return self.handlers[a](cmd)
        raise UserError(f"unknown drone command {a!r} (takeoff, land, goto, hover, estop, reset, release, gains)")

    def fleet_command(self, cmd: msg.Command, source: str = "operator") -> msg.Reply:
        f = self.fleet
        a = cmd.action
        if a == "estop":
            for i in range(len(f.names)):
                f.estop(i, source=source)
            return msg.Reply(True, f"all {len(f.names)} drones stopped")
        if a in ("takeoff", "land"):
            done, refused = [], []
            for i, name in enumerate(f.names):
                try:
                    (f.takeoff(i, source=source) if a == "takeoff" else land_clear(f, i, source=source))
                    done.append(name)
                except (UserError, ValueError) as exc:
                    refused.append(f"{name}: {exc}")
            ok = bool(done) or not refused
            text = f"{a}: {', '.join(done) or 'none'}" + (f"; refused {'; '.join(refused)}" if refused else "")
            return msg.Reply(ok, text)
        if a == "recording":
            if cmd.args.get("on", True):
                return msg.Reply(True, f"recording to {self.start_recording(self.cfg.recording.folder)}")
            return msg.Reply(True, f"recording stopped: {self.stop_recording()}")
        if a in self.handlers:
            return self.handlers[a](cmd)
        known = "".join(", " + h for h in self.handlers)
        raise UserError(f"unknown fleet command {a!r} (takeoff, land, estop, recording{known})")

    def _set_gains(self, i: int, gains: dict[str, float]) -> msg.Reply:
        from groundstation.control.config import DroneGains
        from groundstation.core import schema
        current = {k: v for k, v in schema.to_dict(self.fleet.controller.gains(i)).items() if v is not None}
        current.update(gains)
        new = schema.load(DroneGains, current, "gains")
        self.fleet.controller.set_gains(i, new)
        return msg.Reply(True, f"{self.fleet.names[i]} gains set", {"gains": schema.to_dict(new)})

    # ---- run ------------------------------------------------------------------------------
    def run(self, until: Callable[[Fleet], bool], max_time: float | None = None) -> None:
        """Run the loop until `until(fleet)`, or `[station] max_duration` s have passed (then
        `stopped_by` is "max_duration" and the caller's shutdown lands the fleet)."""
        f = self.fleet
        limit = self.cfg.station.max_duration
        t_start = self.clock.now()

        def stop_or_publish_clock(fleet: Fleet) -> bool:
            t = self.clock.now()
            if t - self._last_clock_pub >= 1.0:
                self._last_clock_pub = t
                self.outbox(fleet.keys.clock, msg.ClockStatus(t=t, tick_p99_ms=round(fleet.stats.p99_ms(), 3),
                                                              missed_deadlines=fleet.stats.missed))
            if limit > 0 and t - t_start >= limit:
                self.stopped_by = "max_duration"
                fleet.alert(None, "max_duration", f"station.max_duration ({limit:g} s) reached: landing the fleet", "warning")
                return True
            return until(fleet)

        f.run(stop_or_publish_clock, max_time=max_time)

    def shutdown(self, land_timeout: float = 20.0) -> None:
        """Land whatever flies (under control; clear of the drones lying on the floor), then stop
        all motors, stop recording, close the bus."""
        if self._closed:
            return
        self._closed = True
        f = self.fleet
        try:
            if self.group is not None:  # no new work; the station lands what flies
                self.group.set_enabled(False)
                self.group.release_all()
            for i, s in enumerate(f.states):
                if s in (State.TAKING_OFF, State.HOVERING, State.FLYING):
                    if f.authority.holder(i) != "estop":
                        f.authority.clear(i)
                    land_clear(f, i)  # straight down unless a wreck or a landed drone lies below
            if any(s in AIRBORNE for s in f.states):
                f.run(lambda fl: not any(s in AIRBORNE for s in fl.states), max_time=land_timeout)
        except Exception as exc:
            log.error("controlled landing failed (%s); stopping motors", exc)
        finally:
            for i, d in enumerate(f.drivers):
                try:
                    if f.states[i] in AIRBORNE or f.states[i] == State.EMERGENCY:
                        d.stop()
                except Exception:
                    pass
            f.disconnect_all()
            if self.group is not None:
                self.group.close()
            for close in self._closers:
                try:
                    close()
                except Exception:
                    pass
            self.stop_recording()  # after every tick's telemetry (the telemetry process records in order)
            f.telemetry_out.close()
            self.backend.close()
            if self.bus is not None:
                self.bus.close()
