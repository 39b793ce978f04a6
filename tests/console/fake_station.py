"""A stand-in station for console tests: the real station's queryables and messages, simple kinematics.

It serves `<prefix>/drone/*/cmd`, `<prefix>/fleet/cmd` and `<prefix>/events/new` with the
real message types and publishes pose/state at `rate` Hz, the arena and regions once a
second, coverage, paths and event statuses, so the console can be tested end to end
while the simulator and the dispatcher are being finished. Drones move at 1 m/s towards
their target; take-off goes to 0.5 m; estop drops the drone (state emergency).
"""
from __future__ import annotations

import threading

import numpy as np

from groundstation.app.config import BusSection
from groundstation.bus import messages as m
from groundstation.bus.regions import ArenaMap, Regions, arena_key, regions_key
from groundstation.bus.session import Bus
from groundstation.core.errors import UserError


class FakeStation:
    def __init__(self, port: int, prefix: str = "gs", names: tuple[str, ...] = ("cf1", "cf2", "cf3"),
                 rate: float = 50.0) -> None:
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self.bus = Bus(BusSection(listen=[self.endpoint], prefix=prefix))
        self.keys = self.bus.keys
        self.names = list(names)
        n = len(names)
        self.size = (4.0, 4.0)
        self.pos = np.array([[0.5 + 1.5 * i, 0.5, 0.0] for i in range(n)])
        self.target = self.pos.copy()
        self.state = ["idle"] * n
        self.group_enabled = True
        self.recording = False
        self.events: dict[str, m.EventStatus] = {}
        self.commands: list[tuple[str, m.Command]] = []
        self.event_requests: list[m.EventRequest] = []
        self.gains: dict[str, dict[str, float]] = {name: {} for name in names}
        self.rate = rate
        self.t = 0.0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.bus.serve(f"{prefix}/drone/*/cmd", m.Command, self._drone_cmd)
        self.bus.serve(self.keys.fleet_cmd, m.Command, self._fleet_cmd)
        self.bus.serve(self.keys.event_new, m.EventRequest, self._event_new)
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    # ---- commands ---------------------------------------------------------------------------
    def _index(self, name: str) -> int:
        if name not in self.names:
            raise UserError(f"unknown drone {name!r} (known: {', '.join(self.names)})")
        return self.names.index(name)

    def _drone_cmd(self, cmd: m.Command, key: str) -> m.Reply:
        name = key.split("/")[-2]
        with self._lock:
            self.commands.append((name, cmd))
            i = self._index(name)
            return self._apply(i, cmd)

    def _apply(self, i: int, cmd: m.Command) -> m.Reply:
        name, s = self.names[i], self.state[i]
        if cmd.action == "takeoff":
            if s != "idle":
                raise UserError(f"cannot takeoff while {s}")
            self.state[i] = "taking_off"
            self.target[i] = [self.pos[i, 0], self.pos[i, 1], 0.5]
            self._path(i, "takeoff")
            return m.Reply(True, f"{name} taking off to 0.50 m")
        if cmd.action == "land":
            if s not in ("hovering", "flying", "taking_off"):
                raise UserError(f"cannot land while {s}")
            self.state[i] = "landing"
            self.target[i] = [self.pos[i, 0], self.pos[i, 1], 0.0]
            self._path(i, "land")
            return m.Reply(True, f"{name} landing")
        if cmd.action == "goto":
            if s not in ("hovering", "flying"):
                raise UserError(f"cannot goto while {s} (take off first)")
            p = np.asarray(cmd.position, dtype=float)
            if p.shape != (3,) or np.any(p[:2] < 0) or np.any(p[:2] > self.size):
                raise UserError(f"position {cmd.position} is outside the arena")
            self.state[i] = "flying"
            self.target[i] = p
            self._path(i, "goto")
            return m.Reply(True, f"{name} flying to {p.tolist()}")
        if cmd.action == "estop":
            self.state[i] = "emergency"
            self.target[i] = [self.pos[i, 0], self.pos[i, 1], 0.0]
            return m.Reply(True, f"{name} motors stopped")
        if cmd.action == "gains":
            bad = [k for k in cmd.gains if not k.startswith(("pos_", "vel_", "yaw_", "mass"))]
            if bad:
                raise UserError(f"gains: unknown gain {bad[0]!r}")
            self.gains[name].update(cmd.gains)
            return m.Reply(True, f"{name} gains set", {"gains": dict(self.gains[name])})
        raise UserError(f"unknown drone command {cmd.action!r}")

    def _fleet_cmd(self, cmd: m.Command, key: str) -> m.Reply:
        with self._lock:
            self.commands.append(("fleet", cmd))
            if cmd.action == "estop":
                for i in range(len(self.names)):
                    self._apply(i, cmd)
                return m.Reply(True, f"all {len(self.names)} drones stopped")
            if cmd.action == "group":
                self.group_enabled = bool(cmd.args.get("enabled", True))
                self._coverage()
                return m.Reply(True, f"group system {'enabled' if self.group_enabled else 'paused'}")
            if cmd.action == "recording":
                self.recording = bool(cmd.args.get("on", True))
                return m.Reply(True, "recording to recordings/fake.mcap" if self.recording else "recording stopped")
            raise UserError(f"unknown fleet command {cmd.action!r}")

    def _event_new(self, req: m.EventRequest, key: str) -> m.Reply:
        with self._lock:
            self.event_requests.append(req)
            if len(req.position) < 2 or not all(0 <= v <= s for v, s in zip(req.position, self.size)):
                raise UserError(f"event position {req.position} is outside the arena")
            if req.m > len(self.names):
                raise UserError(f"event needs m={req.m} UAVs but only {len(self.names)} exist")
            eid = f"e{len(self.events) + 1}"
            ev = m.EventStatus(t=self.t, id=eid, position=list(req.position), m=req.m, service=req.service,
                               arrival=self.t, status="queued")
            self.events[eid] = ev
            self.bus.put(self.keys.event(eid), ev)
            return m.Reply(True, f"event {eid} queued", {"id": eid})

    # ---- publishing ---------------------------------------------------------------------------
    def _path(self, i: int, purpose: str) -> None:
        self.bus.put(self.keys.path(self.names[i]), m.Path(
            t=self.t, name=self.names[i], waypoints=[self.pos[i].tolist(), self.target[i].tolist()],
            speeds=[1.0], purpose=purpose))

    def _coverage(self) -> None:
        self.bus.put(self.keys.coverage, m.Coverage(
            t=self.t, uavs=self.names, positions=[[1.0 + i, 2.0, 0.5] for i in range(len(self.names))],
            cost=1.5, enabled=self.group_enabled))

    def _static(self) -> None:
        p = self.keys.prefix
        self.bus.put(arena_key(p), ArenaMap(t=self.t, size=list(self.size), resolution=0.1,
                                         obstacles=[[[1.8, 1.8], [2.2, 2.2]]]))
        nx, ny = 40, 40
        xs = (np.arange(nx) + 0.5) * 0.1
        z1 = np.minimum((xs[:, None] / (4.0 / len(self.names))).astype(int), len(self.names) - 1) * np.ones((1, ny), int)
        z2 = (z1 + 1) % len(self.names)
        self.bus.put(regions_key(p), Regions.from_arrays(self.t, z1, z2, 0.1, self.names))
        self._coverage()

    def _loop(self) -> None:
        dt = 1.0 / self.rate
        last_static = -1.0
        while not self._stop.wait(dt):
            with self._lock:
                self.t += dt
                for i, name in enumerate(self.names):
                    s = self.state[i]
                    if s == "emergency":
                        self.pos[i, 2] = max(0.0, self.pos[i, 2] - 2.0 * dt)
                    elif s in ("taking_off", "flying", "landing"):
                        d = self.target[i] - self.pos[i]
                        dist = float(np.linalg.norm(d))
                        self.pos[i] = self.target[i] if dist < 1.0 * dt else self.pos[i] + d / dist * 1.0 * dt
                        if dist < 1.0 * dt:
                            self.state[i] = "idle" if s == "landing" else "hovering"
                    self.bus.put(self.keys.pose(name), m.DronePose(
                        t=round(self.t, 3), name=name, position=self.pos[i].round(4).tolist(), velocity=[0.0, 0.0, 0.0],
                        yaw=0.3 * i, quaternion=[0.0, 0.0, 0.0, 1.0], pose_age=0.01))
                    self.bus.put(self.keys.state(name), m.DroneState(
                        t=round(self.t, 3), name=name, state=self.state[i], onboard_state="ok",
                        battery_v=round(4.1 - 0.05 * i - 0.001 * self.t, 4), link_quality=0.97, connected=True,
                        target=self.target[i].round(3).tolist(), cross_track_error=0.01 * (1 + np.sin(self.t + i)),
                        uri=f"radio://0/80/2M/E7E7E7E70{i + 1}", mocap_body=f"body{i + 1}"))
                if self.t - last_static >= 1.0:
                    last_static = self.t
                    self._static()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.bus.close()
