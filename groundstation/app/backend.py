"""Pick the drone backend from the config: the simulator, or Crazyflies over cflib plus mocap.

Like cflib choosing a link by URI scheme, the ground station never looks past this
function: it gets `Driver`s, a `PoseSource` and the `Clock` to run on.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from drivers.base import Driver, DriverGroup, PoseSource

from groundstation.loop.clock import Clock, SimClock, WallClock
from groundstation.app.config import StationConfig
from groundstation.core.errors import UserError


@dataclass
class Backend:
    drivers: dict[str, Driver]
    poses: PoseSource
    clock: Clock
    world: Any = None  # the SimWorld when simulated (fault injection, ground truth for tests)
    group: DriverGroup | None = None  # the drivers' batch fast path, when the backend has one
    closers: list[Callable[[], None]] = field(default_factory=list)

    @property
    def simulated(self) -> bool:
        return self.world is not None

    def close(self) -> None:
        for c in reversed(self.closers):
            try:
                c()
            except Exception:
                pass


def build_backend(cfg: StationConfig, where: str = "config", realtime: bool | None = None) -> Backend:
    """Drivers, pose source and clock for `cfg` (all-sim fleets run on a SimClock)."""
    kinds = {d.driver for d in cfg.drones}
    if len(kinds) > 1:
        raise UserError(f"{where}: drone.driver: mixing sim and crazyflie drones in one station is not supported")
    if kinds == {"sim"}:
        from drivers.sim import SimDriverGroup, make_sim_fleet

        sim_cfg = cfg.sim
        rt = cfg.station.clock == "realtime" if realtime is None else realtime
        clock = SimClock(realtime=rt)
        names = [d.name for d in cfg.drones]
        starts = np.array([d.start for d in cfg.drones], dtype=float)
        world, drivers, mocap = make_sim_fleet(names, starts, clock, sim_cfg, cfg.station.seed)
        group = SimDriverGroup(world, [drivers[n] for n in names])
        return Backend(drivers=drivers, poses=mocap, clock=clock, world=world, group=group, closers=[mocap.close])
    from drivers.crazyflie import make_crazyflie_fleet

    if cfg.mocap.kind == "sim":  # SITL: simulated Crazyflies on CRTP links, started here, with the sim's mocap
        from sim.crtp.sitl import sitl_for_config

        try:
            sitl, poses = sitl_for_config(cfg)
        except (ValueError, OSError) as exc:
            raise UserError(f"{where}: mocap.kind = 'sim' (SITL): {exc}") from None
        drivers = make_crazyflie_fleet(cfg, where, poses=poses, sim_ids=sitl.address_ids)
        return Backend(drivers=drivers, poses=poses, clock=WallClock(), world=None, closers=[poses.close])
    from drivers.mocap import make_pose_source

    poses = make_pose_source(cfg)
    drivers = make_crazyflie_fleet(cfg, where, poses=poses)
    return Backend(drivers=drivers, poses=poses, clock=WallClock(), closers=[poses.close])
