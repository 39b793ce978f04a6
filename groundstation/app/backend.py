"""Pick the drone backend from the config: the simulator, or Crazyflies over cflib plus mocap.

Like cflib choosing a link by URI scheme, the ground station never looks past this
function: it gets `Driver`s, a `PoseSource` and the `Clock` to run on.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from drivers.base import Driver, DriverConfigError, DriverError, DriverGroup, PoseSource
from groundstation.app.config import StationConfig
from groundstation.core.errors import ConfigError, UserError
from groundstation.loop.clock import Clock, SimClock, WallClock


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
        world, sim_drivers, mocap = make_sim_fleet(names, starts, clock, sim_cfg, cfg.station.seed)
        group = SimDriverGroup(world, [sim_drivers[n] for n in names])
        drivers: dict[str, Driver] = dict(sim_drivers)
        return Backend(drivers=drivers, poses=mocap, clock=clock, world=world, group=group, closers=[mocap.close])
    if cfg.mocap.kind == "sim":  # SITL: simulated Crazyflies on CRTP links, started here, with the sim's mocap
        from sim.crtp.sitl import sitl_for_config

        try:
            sitl, sitl_poses = sitl_for_config(cfg)
        except (ValueError, OSError) as exc:
            raise UserError(f"{where}: mocap.kind = 'sim' (SITL): {exc}") from None
        drivers = make_crazyflie_fleet(cfg, where, poses=sitl_poses, sim_ids=sitl.address_ids)
        return Backend(drivers=drivers, poses=sitl_poses, clock=WallClock(), world=None, closers=[sitl_poses.close])
    poses = make_pose_source(cfg)
    try:
        drivers = make_crazyflie_fleet(cfg, where, poses=poses)
    except BaseException:  # no radio, a bad budget...: the mocap thread must not outlive the error
        poses.close()
        raise
    return Backend(drivers=drivers, poses=poses, clock=WallClock(), closers=[poses.close])


def make_crazyflie_fleet(cfg: StationConfig, where: str = "config", poses: PoseSource | None = None,
                         sim_ids: dict[str, int] | None = None) -> dict[str, Driver]:
    """Drivers (not yet connected) for every `driver = "crazyflie"` drone of a station config,
    after checking the radio budget. Packed poses go through one broadcaster per radio
    channel; with `poses` (the station's PoseSource) a `PoseForwarder` streams them to the
    estimators at `radio.pose_hz` from the moment the links are up."""
    from drivers.crazyflie import CrazyflieDriver, PoseForwarder
    from drivers.radio import broadcasters_for, check_radio_budget

    radio = cfg.radio
    try:
        check_radio_budget(cfg, where)
    except DriverConfigError as exc:
        raise ConfigError(str(exc)) from None
    drones = [(d.name, d.uri) for d in cfg.drones if d.driver == "crazyflie"]
    try:
        sinks = broadcasters_for(drones, radio, sim_ids)
    except DriverError as exc:  # the packed-pose broadcaster opens each Crazyradio first
        import re

        from drivers.crazyflie import link_failure

        m = re.match(r"^(radio://\d+)", str(exc))
        raise DriverError(link_failure("radio.pack_poses", m.group(1) if m else "radio://0", str(exc), 0.0)[0]) from None
    crazyflies = {n: CrazyflieDriver(n, u, radio, pose_sink=sinks.get(n)) for n, u in drones}
    if poses is not None:
        bodies = {d.name: d.mocap_body or d.name for d in cfg.drones}
        PoseForwarder(poses, crazyflies, bodies, radio.pose_hz).start()
    drivers: dict[str, Driver] = dict(crazyflies)
    return drivers


def make_pose_source(cfg: StationConfig) -> PoseSource:
    """The station config's `[mocap]` as a PoseSource for its drones (`mocap_body or name`).

    `kind = "sim"` with every drone a Crazyflie on a udp:// link (config/sitl.toml) starts
    those simulated Crazyflies in this process (`sim.crtp.sitl`) and returns their mocap;
    closing it stops them."""
    from drivers.mocap import MocapPoseSource

    m = cfg.mocap
    if m.kind == "sim":
        from sim.crtp.sitl import sitl_for_config

        try:
            return sitl_for_config(cfg)[1]
        except (ValueError, OSError) as exc:
            raise UserError(f"mocap.kind = 'sim': {exc}") from None
    bodies = {d.name: d.mocap_body or d.name for d in cfg.drones}
    try:
        return MocapPoseSource(m.kind, m.host, bodies, dict(m.options), connect_timeout=m.connect_timeout)
    except (ConnectionError, ValueError) as exc:
        raise UserError(str(exc)) from None
