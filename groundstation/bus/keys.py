"""The Zenoh key space, under a configurable prefix (default `gs`).

    <prefix>/drone/<name>/pose       DronePose      every tick (`[station] drone_telemetry_rate`)
    <prefix>/drone/<name>/state      DroneState     every tick (`[station] drone_telemetry_rate`)
    <prefix>/drone/<name>/setpoint   Setpoint       every tick (`[station] drone_telemetry_rate`)
    <prefix>/fleet/telemetry         FleetTelemetry every tick: all drones' pose, state, setpoint
    <prefix>/drone/<name>/path       Path           on every new path
    <prefix>/drone/<name>/cmd        queryable: Command -> Reply
    <prefix>/fleet/cmd               queryable: Command -> Reply (all drones, group system, recording)
    <prefix>/events/new              queryable: EventRequest -> Reply (data: {"id": N})
    <prefix>/events/<id>             EventStatus    on every change
    <prefix>/group/coverage          Coverage       on every re-coverage
    <prefix>/group/regions           Regions        on every re-coverage (Z^1, Z^2 owners per cell)
    <prefix>/group/arena             ArenaMap          once per second (size, resolution, obstacles)
    <prefix>/clock                   Clock          once per second
    <prefix>/alerts                  Alert          failsafes, crashes, link loss
    <prefix>/station/alive           liveliness token of a running station
"""
from __future__ import annotations

from dataclasses import dataclass

from groundstation.bus import messages as m


@dataclass(frozen=True)
class Keys:
    prefix: str = "gs"

    def drone(self, name: str, topic: str) -> str:
        return f"{self.prefix}/drone/{name}/{topic}"

    def pose(self, name: str) -> str:
        return self.drone(name, "pose")

    def state(self, name: str) -> str:
        return self.drone(name, "state")

    def setpoint(self, name: str) -> str:
        return self.drone(name, "setpoint")

    def path(self, name: str) -> str:
        return self.drone(name, "path")

    def drone_cmd(self, name: str) -> str:
        return self.drone(name, "cmd")

    @property
    def fleet_telemetry(self) -> str:
        return f"{self.prefix}/fleet/telemetry"

    @property
    def fleet_cmd(self) -> str:
        return f"{self.prefix}/fleet/cmd"

    @property
    def event_new(self) -> str:
        return f"{self.prefix}/events/new"

    def event(self, event_id: str) -> str:
        return f"{self.prefix}/events/{event_id}"

    @property
    def coverage(self) -> str:
        return f"{self.prefix}/group/coverage"

    @property
    def clock(self) -> str:
        return f"{self.prefix}/clock"

    @property
    def alerts(self) -> str:
        return f"{self.prefix}/alerts"

    @property
    def alive(self) -> str:
        return f"{self.prefix}/station/alive"

    @property
    def everything(self) -> str:
        return f"{self.prefix}/**"

    def message_type(self, key: str) -> type | None:
        """The message type published on `key`, or None for keys outside the key space."""
        parts = key.split("/")
        pre = self.prefix.split("/")
        if parts[: len(pre)] != pre:
            return None
        rest = parts[len(pre):]
        if len(rest) == 3 and rest[0] == "drone":
            return {"pose": m.DronePose, "state": m.DroneState, "setpoint": m.Setpoint, "path": m.Path}.get(rest[2])
        if len(rest) == 2 and rest[0] == "events" and rest[1] != "new":
            return m.EventStatus
        if rest[:1] == ["group"] and rest[1:] in (["arena"], ["regions"]):
            from groundstation.bus.regions import ArenaMap, Regions  # the console's map messages

            return ArenaMap if rest[1] == "arena" else Regions
        return {("fleet", "telemetry"): m.FleetTelemetry, ("group", "coverage"): m.Coverage,
                 ("clock",): m.ClockStatus, ("alerts",): m.Alert}.get(tuple(rest))
