"""Crash / motor-failure failsafe: stop that drone's motors, reassign its work.

Seen from outside the drone, a failed motor or a collision shows as an attitude no command
asks for (tilt from the mocap quaternion above `max_tilt`; the controller never commands
more than ~0.35 rad) or a fall (estimated vertical speed below -`fall_speed`). Either,
sustained for `debounce` s while airborne, triggers the emergency stop of that drone (motors
off this tick, as Crazyswarm2's emergency stop). The fleet itself stops drones whose
firmware reports `crashed` or `motor_fault`. Whatever put a drone into `emergency` (this
failsafe, the firmware, an operator's estop), it is reported unavailable at once and
available again after a reset.
"""
from __future__ import annotations

import numpy as np

from groundstation.loop.fleet import Fleet
from groundstation.loop.statemachine import AIRBORNE, State
from groundstation.safety.config import CrashConfig
from groundstation.safety.hooks import Failsafe, SafetyHooks


def tilt_of(quaternions: np.ndarray) -> np.ndarray:
    """Angle (rad) between body z and world z for quaternions (n, 4) in (x, y, z, w) order."""
    q = np.asarray(quaternions, dtype=float)
    cz = 1.0 - 2.0 * (q[:, 0] ** 2 + q[:, 1] ** 2)
    return np.arccos(np.clip(cz, -1.0, 1.0))


class CrashFailsafe(Failsafe):
    kind = "crash"

    def __init__(self, fleet: Fleet, hooks: SafetyHooks, cfg: CrashConfig) -> None:
        super().__init__(fleet, hooks)
        self.cfg = cfg
        self.since = np.full(self.n, np.nan)  # time the condition started
        self.emergency = np.zeros(self.n, dtype=bool)

    def _tilts(self, fleet: Fleet) -> np.ndarray:
        """Tilt (rad) from each drone's latest mocap quaternion (level before its first pose)."""
        return np.where(np.isfinite(fleet.last_pose_t), tilt_of(fleet.quats), 0.0)

    def step(self, fleet: Fleet) -> None:
        est, t = fleet.estimate, fleet.clock.now()
        if est is None:
            return
        states = fleet.states
        airborne = states.mask(AIRBORNE)
        tilt = self._tilts(fleet)
        fall = est.valid & (est.velocity[:, 2] < -self.cfg.fall_speed)
        bad = airborne & ((tilt > self.cfg.max_tilt) | fall)
        start = bad & np.isnan(self.since)
        self.since[start] = t
        self.since[~bad] = np.nan
        for i in map(int, (bad & (t - self.since >= self.cfg.debounce - 1e-9)).nonzero()[0]):
            self.hooks.claim(i, self.kind)
            why = (f"tilt {np.degrees(tilt[i]):.0f} deg" if tilt[i] > self.cfg.max_tilt
                   else f"falling at {-est.velocity[i, 2]:.2f} m/s")
            fleet.estop(i, source=self.source)
            self.fire(i, "crash_detected", f"{why}: crash or motor failure, motors stopped, work reassigned")
            self.since[i] = np.nan
        em = states.mask(State.EMERGENCY)
        for i in map(int, (em & ~self.emergency).nonzero()[0]):
            self.hooks.mark_unavailable(i, "emergency")
        for i in map(int, (~em & self.emergency).nonzero()[0]):
            self.hooks.release(i, self.kind)
            self.hooks.mark_available(i, "emergency")
        self.emergency = em
