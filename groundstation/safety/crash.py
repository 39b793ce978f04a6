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
from numba import njit

from groundstation.control.estimator import Estimate
from groundstation.loop.fleet import Fleet
from groundstation.loop.statemachine import AIRBORNE, CODES, State
from groundstation.safety.config import CrashConfig
from groundstation.safety.hooks import Failsafe, SafetyHooks, state_table

EMERGENCY_CODE = CODES[State.EMERGENCY]


def tilt_of(quaternions: np.ndarray) -> np.ndarray:
    """Angle (rad) between body z and world z for quaternions (n, 4) in (x, y, z, w) order."""
    q = np.asarray(quaternions, dtype=float)
    cz = 1.0 - 2.0 * (q[:, 0] ** 2 + q[:, 1] ** 2)
    return np.arccos(np.clip(cz, -1.0, 1.0))


def tilt_cos_limit(max_tilt: float) -> float:
    """Body-z cosine below which a tilt may exceed `max_tilt` (with room for arccos rounding); +inf
    (always check exactly) for a limit the margin cannot cover."""
    return float(np.cos(max_tilt)) + 1e-6 if 1e-3 < max_tilt < 3.1 else np.inf


@njit(cache=True)
def crash_kernel(codes, airborne, quats, last_pose_t, valid, velocity, since, t, cz_limit, max_tilt, fall_speed,
                 debounce, fire, emergency, em_code):  # pragma: no cover
    """The tick's crash test where no airborne drone may be tilted past `max_tilt` (body-z cosine
    >= `cz_limit`, so the tilt is not needed): updates `since` (start of the condition, NaN when
    not bad), writes `fire` (debounced), and returns (fires, emergency flips: `codes == em_code`
    differs from `emergency`). Returns (-1, 0) and changes nothing when a tilt needs the exact
    test (`tilt_of`)."""
    n = codes.size
    for i in range(n):
        if airborne[codes[i]] and np.isfinite(last_pose_t[i]):
            if 1.0 - 2.0 * (quats[i, 0] ** 2 + quats[i, 1] ** 2) < cz_limit:
                return -1, 0
    level_bad = 0.0 > max_tilt  # tilt of a drone without a pose yet
    fires = 0
    flips = 0
    for i in range(n):
        bad = airborne[codes[i]] and ((level_bad and not np.isfinite(last_pose_t[i]))
                                      or (valid[i] and velocity[i, 2] < -fall_speed))
        if not bad:
            since[i] = np.nan
        elif np.isnan(since[i]):
            since[i] = t
        fire[i] = bad and t - since[i] >= debounce - 1e-9
        fires += fire[i]
        flips += (codes[i] == em_code) != emergency[i]
    return fires, flips


class CrashFailsafe(Failsafe):
    kind = "crash"

    def __init__(self, fleet: Fleet, hooks: SafetyHooks, cfg: CrashConfig) -> None:
        super().__init__(fleet, hooks)
        self.cfg = cfg
        self.since = np.full(self.n, np.nan)  # time the condition started
        self.emergency = np.zeros(self.n, dtype=bool)
        self._fire = np.zeros(self.n, dtype=bool)
        self._airborne = state_table(AIRBORNE)
        self._cz_limit = tilt_cos_limit(cfg.max_tilt)

    def _tilts(self, fleet: Fleet) -> np.ndarray:
        """Tilt (rad) from each drone's latest mocap quaternion (level before its first pose)."""
        return np.where(np.isfinite(fleet.last_pose_t), tilt_of(fleet.quats), 0.0)

    def step(self, fleet: Fleet) -> None:
        est, t = fleet.estimate, fleet.clock.now()
        if est is None:
            return
        c = self.cfg
        fires, flips = crash_kernel(fleet.states.codes, self._airborne, fleet.quats, fleet.last_pose_t, est.valid,
                                    est.velocity, self.since, t, self._cz_limit, c.max_tilt, c.fall_speed, c.debounce,
                                    self._fire, self.emergency, EMERGENCY_CODE)
        if fires < 0:  # a drone tilted near or past the limit: the exact test
            self._step_exact(fleet, est, t)
        elif fires:
            self._stop(fleet, est, self._fire, self._tilts(fleet))
        if fires or flips:
            self._emergencies(fleet)

    def _step_exact(self, fleet: Fleet, est: Estimate, t: float) -> None:
        """The crash test with every drone's tilt (what `crash_kernel` does when no tilt matters)."""
        airborne = fleet.states.mask(AIRBORNE)
        tilt = self._tilts(fleet)
        fall = est.valid & (est.velocity[:, 2] < -self.cfg.fall_speed)
        bad = airborne & ((tilt > self.cfg.max_tilt) | fall)
        start = bad & np.isnan(self.since)
        self.since[start] = t
        self.since[~bad] = np.nan
        self._stop(fleet, est, bad & (t - self.since >= self.cfg.debounce - 1e-9), tilt)

    def _stop(self, fleet: Fleet, est: Estimate, fire: np.ndarray, tilt: np.ndarray) -> None:
        for i in map(int, fire.nonzero()[0]):
            self.hooks.claim(i, self.kind)
            why = (f"tilt {np.degrees(tilt[i]):.0f} deg" if tilt[i] > self.cfg.max_tilt
                   else f"falling at {-est.velocity[i, 2]:.2f} m/s")
            fleet.estop(i, source=self.source)
            self.fire(i, "crash_detected", f"{why}: crash or motor failure, motors stopped, work reassigned")
            self.since[i] = np.nan

    def _emergencies(self, fleet: Fleet) -> None:
        em = fleet.states.mask(State.EMERGENCY)
        for i in map(int, (em & ~self.emergency).nonzero()[0]):
            self.hooks.mark_unavailable(i, "emergency")
        for i in map(int, (~em & self.emergency).nonzero()[0]):
            self.hooks.release(i, self.kind)
            self.hooks.mark_available(i, "emergency")
        self.emergency = em
