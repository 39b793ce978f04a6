"""Attach the failsafes to a fleet (or a station): `install_failsafes(target, config)`."""
from __future__ import annotations

from typing import Any

from groundstation.safety.battery import LowBatteryFailsafe
from groundstation.safety.config import SafetyConfig, load_safety_config
from groundstation.safety.crash import CrashFailsafe
from groundstation.safety.geofence import GeofenceFailsafe
from groundstation.safety.hooks import Failsafe, SafetyHooks
from groundstation.safety.link import LinkFailsafe
from groundstation.safety.loop_rate import LoopRateMonitor
from groundstation.safety.mocap_loss import MocapLossFailsafe


def safety_config_of(station_cfg: Any, where: str = "config") -> SafetyConfig:
    """The `[safety]` table of a station config (a SafetyConfig, a plain dict, or absent)."""
    s = getattr(station_cfg, "safety", None)
    if isinstance(s, SafetyConfig):
        return s
    if s is None and isinstance(getattr(station_cfg, "mission", None), dict):
        s = station_cfg.mission.get("safety")
    return load_safety_config(s, where)


def install_failsafes(target: Any, config: SafetyConfig | None = None,
                      hooks: SafetyHooks | None = None) -> list[Failsafe]:
    """Append every enabled failsafe to `target`'s fleet listeners, highest priority first.

    `target` is a `Station` or a `Fleet`; a fleet that has failsafes already gets them back
    unchanged (Station.start installs them from `[safety]`). `config` defaults to the station config's
    `[safety]` table. All failsafes share one `SafetyHooks` (returned as `.hooks` of each):
    subscribe `hooks.on_drone_unavailable.append(cb(name, reason))` to reassign work.
    """
    fleet = getattr(target, "fleet", target)
    present = [x for x in fleet.listeners if isinstance(x, Failsafe)]
    if present:  # installed already (Station.start does it): never run two sets
        return present
    cfg = config if config is not None else safety_config_of(fleet.cfg)
    hooks = hooks or SafetyHooks(fleet.names, fleet.authority)
    made: list[Failsafe] = []
    if cfg.crash.enabled:
        made.append(CrashFailsafe(fleet, hooks, cfg.crash))
    if cfg.mocap_loss.enabled:
        made.append(MocapLossFailsafe(fleet, hooks, cfg.mocap_loss))
    if cfg.geofence.enabled:
        made.append(GeofenceFailsafe(fleet, hooks, cfg.geofence))
    if cfg.battery.enabled:
        made.append(LowBatteryFailsafe(fleet, hooks, cfg.battery))
    if cfg.link.enabled:
        made.append(LinkFailsafe(fleet, hooks, cfg.link))
    fleet.listeners.extend(made)
    if not any(isinstance(x, LoopRateMonitor) for x in fleet.listeners):
        fleet.listeners.append(LoopRateMonitor())  # not a failsafe: it only tells the operator
    return made


def hooks_of(failsafes: list[Failsafe]) -> SafetyHooks:
    """The SafetyHooks shared by the failsafes `install_failsafes` returned."""
    if not failsafes:
        raise ValueError("no failsafes installed (all disabled)")
    return failsafes[0].hooks
