"""The real firmware's log and parameter tables (TOC) for a Crazyflie 2.1, with defaults.

`firmware_toc.json` holds the 603 log variables and 395 parameters of crazyflie-firmware
(`LOG_GROUP_START` / `PARAM_GROUP_START` blocks of `src/**/*.c`, copied from
shared/reference/firmware-toc.md): group, name, type and the `PERSISTENT` / `RONLY` flags.
A stock `cf2` build compiles every deck driver in, so their groups are in the table of a
deckless drone too; their values stay 0 there (`deck.bc*` = 0: no deck attached), as the real
firmware reports. The `firmware` group (`version.c`, generated at build time) is added, and
`led.bitmask` (`src/drivers/src/led.c`, the onboard LEDs' override: cflib's `sbs_swarm.py`
light check sets it), which the reference extraction misses.

`PARAM_DEFAULTS` are the firmware's initial values for the parameters whose value means
something to a client (gains, limits, estimator settings); every other parameter starts at 0.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from sim.crtp import protocol as p

# log.h LOG_* type ids; param.h PARAM_* type bytes (size bits 0-1, float bit 2, unsigned bit 3)
_LOG_TYPE = {"UINT8": p.LOG_UINT8, "UINT16": p.LOG_UINT16, "UINT32": p.LOG_UINT32, "INT8": p.LOG_INT8,
             "INT16": p.LOG_INT16, "INT32": p.LOG_INT32, "FLOAT": p.LOG_FLOAT, "FP16": p.LOG_FP16}
_PARAM_TYPE = {"UINT8": 0x08, "UINT16": 0x09, "UINT32": 0x0A, "INT8": 0x00, "INT16": 0x01, "INT32": 0x02,
               "FLOAT": 0x06}
PARAM_EXTENDED = 0x10  # param.h: the entry has an extended type (PARAM_PERSISTENT)
EXTENDED_PERSISTENT = 1


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: its TOC entry, whether it is persistent, and its boot value."""

    entry: p.TocEntry
    persistent: bool
    default: float


def _load() -> dict:
    return json.loads((Path(__file__).with_name("firmware_toc.json")).read_text())


# initial values (firmware sources named per group); SI as the firmware keeps them
PARAM_DEFAULTS: dict[str, float] = {
    # stabilizer.c / estimator.c / controller.c: auto-select on a deckless drone
    "stabilizer.estimator": 1, "stabilizer.controller": 1,
    # kalman_core.c / estimator_kalman.c
    "kalman.maxPos": 100.0, "kalman.maxVel": 10.0, "kalman.pNAcc_xy": 0.5, "kalman.pNAcc_z": 1.0,
    "kalman.pNVel": 0.0, "kalman.pNPos": 0.0, "kalman.pNAtt": 0.0, "kalman.mNBaro": 2.0,
    "kalman.mNGyro_rollpitch": 0.1, "kalman.mNGyro_yaw": 0.1, "kalman.robustTdoa": 0, "kalman.robustTwr": 0,
    # crtp_localization_service.c
    "locSrv.extPosStdDev": 0.01, "locSrv.extQuatStdDev": 4.5e-3,
    # crtp_commander_high_level.c, commander.c
    "hlCommander.vtoff": 0.5, "hlCommander.vland": 0.5, "commander.enHighLevel": 1,
    # pm_stm32f4.c
    "pm.lowVoltage": 3.2, "pm.criticalLowVoltage": 3.0,
    # supervisor.c / platform_defaults.h
    "supervisor.prefltTimeout": 30000, "supervisor.landedTimeout": 3000, "supervisor.tmblChckEn": 1,
    # attitude_pid_controller.c (platform_defaults_cf2.h)
    "pid_attitude.roll_kp": 6.0, "pid_attitude.roll_ki": 3.0, "pid_attitude.roll_kd": 0.0,
    "pid_attitude.pitch_kp": 6.0, "pid_attitude.pitch_ki": 3.0, "pid_attitude.pitch_kd": 0.0,
    "pid_attitude.yaw_kp": 6.0, "pid_attitude.yaw_ki": 1.0, "pid_attitude.yaw_kd": 0.35,
    "pid_attitude.yawMaxDelta": 0.0, "pid_attitude.attFiltCut": 15.0,
    "pid_rate.roll_kp": 250.0, "pid_rate.roll_ki": 500.0, "pid_rate.roll_kd": 2.5,
    "pid_rate.pitch_kp": 250.0, "pid_rate.pitch_ki": 500.0, "pid_rate.pitch_kd": 2.5,
    "pid_rate.yaw_kp": 120.0, "pid_rate.yaw_ki": 16.7, "pid_rate.yaw_kd": 0.0,
    "pid_rate.omxFiltCut": 160.0, "pid_rate.omyFiltCut": 160.0, "pid_rate.omzFiltCut": 160.0,
    # position_controller_pid.c
    "posCtlPid.xKp": 2.0, "posCtlPid.xKi": 0.0, "posCtlPid.yKp": 2.0, "posCtlPid.yKi": 0.0,
    "posCtlPid.zKp": 2.0, "posCtlPid.zKi": 0.5, "posCtlPid.thrustBase": 36000, "posCtlPid.thrustMin": 20000,
    "posCtlPid.rLimit": 20.0, "posCtlPid.pLimit": 20.0, "posCtlPid.xVelMax": 1.0, "posCtlPid.yVelMax": 1.0,
    "posCtlPid.zVelMax": 1.0,
    "velCtlPid.vxKp": 25.0, "velCtlPid.vxKi": 1.0, "velCtlPid.vyKp": 25.0, "velCtlPid.vyKi": 1.0,
    "velCtlPid.vzKp": 25.0, "velCtlPid.vzKi": 15.0,
    # controller_mellinger.c (listed so a client reading them sees the firmware's numbers)
    "ctrlMel.kp_xy": 0.4, "ctrlMel.kd_xy": 0.2, "ctrlMel.ki_xy": 0.05, "ctrlMel.i_range_xy": 2.0,
    "ctrlMel.kp_z": 1.25, "ctrlMel.kd_z": 0.4, "ctrlMel.ki_z": 0.05, "ctrlMel.i_range_z": 0.4,
    "ctrlMel.mass": 0.032, "ctrlMel.massThrust": 132000, "ctrlMel.kR_xy": 70000, "ctrlMel.kR_z": 60000,
    "ctrlMel.kw_xy": 20000, "ctrlMel.kw_z": 12000,
    # sensfusion6.c, system.c, sound, cpu
    "sensfusion6.kp": 0.4, "sensfusion6.ki": 0.002, "sensfusion6.beta": 0.01, "sensfusion6.baseZacc": 1.0,
    "system.selftestPassed": 1, "cpu.flash": 1024, "cpu.id0": 0x00430032, "cpu.id1": 0x31365104,
    "cpu.id2": 0x34323436, "imu_sensors.BMP3XX": 1, "sound.neffect": 0, "ring.neffect": 0,
    "powerDist.idleThrust": 0, "crtpsrv.echoDelay": 0,
    "firmware.revision0": 0x5117C0DE, "firmware.revision1": 0, "firmware.modified": 0,
}

_EXTRA_PARAMS = [["firmware", "revision0", "UINT32", "RONLY"], ["firmware", "revision1", "UINT16", "RONLY"],
                 ["firmware", "modified", "UINT8", "RONLY"], ["led", "bitmask", "UINT8"]]


def build_tables() -> tuple[list[p.TocEntry], list[ParamSpec]]:
    """(log entries, parameter specs) in TOC order."""
    raw = _load()
    logs = [p.TocEntry(g, n, _LOG_TYPE[t]) for g, n, t, *_ in raw["log"]]
    params = []
    for g, n, t, *flags in raw["param"] + _EXTRA_PARAMS:
        entry = p.TocEntry(g, n, _PARAM_TYPE[t], "RONLY" in flags, "PERSISTENT" in flags)
        params.append(ParamSpec(entry, "PERSISTENT" in flags, float(PARAM_DEFAULTS.get(f"{g}.{n}", 0.0))))
    return logs, params


LOGS, PARAM_SPECS = build_tables()
PARAMS: list[tuple[p.TocEntry, float]] = [(s.entry, s.default) for s in PARAM_SPECS]
