"""Failsafes (one module each, each a fleet listener) and bus access control.

    install_failsafes(station_or_fleet, SafetyConfig) -> [failsafe, ...]
    hooks_of(failsafes).on_drone_unavailable.append(callback(name, reason))
"""
from groundstation.safety.config import (
                     BatteryConfig,
                     CrashConfig,
                     GeofenceConfig,
                     LinkConfig,
                     MocapLossConfig,
                     SafetyConfig,
                     load_safety_config,
)
from groundstation.safety.hooks import Failsafe, Firing, SafetyHooks
from groundstation.safety.install import hooks_of, install_failsafes, safety_config_of

__all__ = ["SafetyConfig", "MocapLossConfig", "BatteryConfig", "GeofenceConfig", "CrashConfig", "LinkConfig",
           "load_safety_config", "Failsafe", "Firing", "SafetyHooks", "install_failsafes", "hooks_of",
           "safety_config_of"]
