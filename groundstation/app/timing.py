"""How long one control tick of a station config takes on this machine (for `check`).

`measure_tick(cfg)` builds the config's fleet against the simulator (real drivers and mocap
replaced by simulated ones: nothing is connected), runs a few warm-up ticks, then times a
short stretch: the loop's work per tick, plus the physics when the fleet is simulated (a
simulated station paced to the wall clock steps the physics in the same thread). Compared
with the tick budget 1 / `[station] rate`: above the budget the loop misses every deadline.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from groundstation.app.config import MocapSection, StationConfig

WARMUP_TICKS = 5
MAX_TICKS = 40
MAX_SECONDS = 1.5  # of timing (after the fleet is built)
REFUSE_AT = 1.0  # of the budget: the loop cannot keep its rate
WARN_AT = 0.5  # of the budget: little margin for the bus, the recorder and other programs


@dataclass(frozen=True)
class TickTiming:
    seconds: float  # median wall time of one tick (s)
    budget: float  # 1 / rate (s)
    ticks: int  # ticks timed
    includes_physics: bool

    @property
    def load(self) -> float:
        return self.seconds / self.budget

    def describe(self) -> str:
        what = "tick and physics step" if self.includes_physics else "tick"
        return (f"a {what} takes {self.seconds * 1e3:.2f} ms of the {self.budget * 1e3:.2f} ms budget "
                f"({self.load:.0%}, median of {self.ticks})")


def measure_tick(cfg: StationConfig) -> TickTiming:
    """Time the control loop of `cfg` on this machine (a simulated twin of the fleet)."""
    from groundstation.app.station import Station

    twin = dataclasses.replace(
        cfg, drones=[dataclasses.replace(d, driver="sim", uri="") for d in cfg.drones], mocap=MocapSection(),
        recording=dataclasses.replace(cfg.recording, enabled=False), sim=dataclasses.replace(cfg.sim, faults=[]))
    station = Station(twin, "timing", bus=False, record=False, realtime=False)
    physics = cfg.all_sim
    try:
        station.start()
        f = station.fleet
        for _ in range(WARMUP_TICKS):
            _step(station, physics)
        times: list[float] = []
        deadline = time.perf_counter() + MAX_SECONDS
        while len(times) < MAX_TICKS and (len(times) < 5 or time.perf_counter() < deadline):
            t0 = time.perf_counter()
            _step(station, physics)
            times.append(time.perf_counter() - t0)
        return TickTiming(seconds=float(np.median(times)), budget=f.dt, ticks=len(times), includes_physics=physics)
    finally:
        station.shutdown(land_timeout=0.0)


def _step(station, physics: bool) -> None:
    f = station.fleet
    f.tick()
    if physics:
        station.clock.sleep_until(station.clock.now() + f.dt)
