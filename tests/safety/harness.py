"""A small simulated station with failsafes and a monitor of what matters for safety."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from groundstation.app.config import StationConfig
from groundstation.app.station import Station
from groundstation.bus import messages as msg
from groundstation.core import schema
from groundstation.loop.statemachine import AIRBORNE, State
from groundstation.safety import SafetyConfig, hooks_of, install_failsafes


def station_config(n: int = 3, starts: list[list[float]] | None = None, obstacles: list | None = None,
                   size: tuple[float, float] = (4.0, 4.0), recording: str | None = None, **sections) -> StationConfig:
    starts = starts or [[0.8 + k * 1.0, 0.8, 0.0] for k in range(n)]
    data = {"arena": {"size": list(size), "resolution": 0.1, "obstacle": obstacles or []},
            "drone": [{"name": f"cf{k + 1}", "start": s} for k, s in enumerate(starts)],
            "recording": {"enabled": recording is not None, "folder": recording or "recordings"},
            "station": {"seed": 5}}
    data.update(sections)
    return schema.load(StationConfig, data, "test")


@dataclass
class Monitor:
    """Fleet listener run after the failsafes: separations, uncommanded airborne drones, alerts."""

    station: Station
    min_sep: float = np.inf
    uncommanded: list[tuple[float, str]] = field(default_factory=list)
    alerts: list[msg.Alert] = field(default_factory=list)
    z_min_seen: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.station.outbox.taps.append(self._tap)

    def _tap(self, key: str, payload: bytes) -> None:
        if key.endswith("/alerts"):
            self.alerts.append(msg.decode(msg.Alert, payload))

    def __call__(self, fleet) -> None:
        w = self.station.backend.world
        p = w.positions
        flying = p[:, 2] > 0.05
        if flying.sum() > 1:
            q = p[flying]
            d = np.linalg.norm(q[:, None] - q[None], axis=-1) + np.eye(len(q)) * 1e9
            self.min_sep = min(self.min_sep, float(d.min()))
        ctl = fleet.controller
        for i, s in enumerate(fleet.states):
            if s in AIRBORNE and (ctl.kind[i] == 0 or not fleet.estimate.valid[i]):
                self.uncommanded.append((fleet.clock.now(), fleet.names[i]))

    def kinds(self, drone: str | None = None) -> list[str]:
        return [a.kind for a in self.alerts if drone is None or a.drone == drone]

    def first(self, kind: str, drone: str) -> float:
        ts = [a.t for a in self.alerts if a.kind == kind and a.drone == drone]
        assert ts, f"no {kind!r} alert for {drone} (alerts: {[(a.drone, a.kind) for a in self.alerts]})"
        return ts[0]


class Rig:
    """Station (sim, no bus) + failsafes + monitor; `hover_all()` takes every drone up."""

    def __init__(self, cfg: StationConfig, safety: SafetyConfig | None = None, record: bool = False) -> None:
        if safety is not None and hasattr(cfg, "safety"):
            cfg = dataclasses.replace(cfg, safety=safety)
        self.station = Station(cfg, "test", bus=False, record=record)
        self.fleet = self.station.fleet
        self.world = self.station.backend.world
        self.station.start()  # installs the failsafes of cfg.safety
        self.failsafes = getattr(self.station, "failsafes", None) or install_failsafes(self.station, safety or SafetyConfig())
        self.hooks = hooks_of(self.failsafes)
        self.unavailable: list[tuple[str, str]] = []
        self.available: list[str] = []
        self.hooks.on_drone_unavailable.append(lambda n, r: self.unavailable.append((n, r)))
        self.hooks.on_drone_available.append(self.available.append)
        self.monitor = Monitor(self.station)
        self.fleet.listeners.append(self.monitor)

    @property
    def t(self) -> float:
        return self.station.clock.now()

    def run_for(self, seconds: float) -> None:
        end = self.t + seconds
        self.station.run(lambda fl: fl.clock.now() >= end - 1e-9, max_time=seconds + 5)

    def run_until(self, cond, timeout: float) -> float:
        t0 = self.t
        self.station.run(lambda fl: cond(fl) or fl.clock.now() - t0 >= timeout, max_time=timeout + 5)
        return self.t - t0

    def hover_all(self) -> None:
        self.run_for(0.1)  # the first poses arrive: never take off blind
        for i in range(len(self.fleet.names)):
            self.fleet.takeoff(i)
        self.run_until(lambda fl: all(s == State.HOVERING for s in fl.states), 15)
        assert all(s == State.HOVERING for s in self.fleet.states), self.fleet.states
        self.run_for(2.0)  # settle (and let the failsafes learn the hover thrust)

    def sim_events(self, kind: str) -> list[msg.Alert]:
        return [a for a in self.monitor.alerts if a.kind == f"sim.{kind}"]

    def close(self) -> None:
        self.station.shutdown(land_timeout=15)
