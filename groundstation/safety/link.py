"""Radio link failsafe (reporting): the fleet already marks a silent drone `lost`, sends it
nothing until the link is back, then leaves it idle (old commands dropped). This reports
the loss with what the firmware will do on its own (level after 0.5 s, motors off after 2 s
without setpoints), reassigns the drone's work, reports the outage length on reconnection,
and warns when the link quality stays below `min_quality` for `debounce` s. A drone still
airborne when its link returns (the firmware levels it for up to 2 s) gets a fresh command:
it is landed under control where it is, or, if a drone lies on the floor below (within the
fleet's separation distance), first flown at its height to the nearest clear point
(`landing.clear_spot`) and landed there; its old command is never resumed. It stays
unavailable for new work until that landing is over.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from groundstation.core.errors import UserError
from groundstation.loop.fleet import Fleet
from groundstation.loop.statemachine import AIRBORNE, CODES, State, TransitionError
from groundstation.safety.config import LinkConfig
from groundstation.safety.hooks import Failsafe, SafetyHooks, state_table
from groundstation.safety.landing import clear_spot, floor_free_below

ARRIVED = 0.15  # m, horizontal distance to the clear point that counts as arrived
LOST_CODE = CODES[State.LOST]


@njit(cache=True)
def link_kernel(codes, lost_code, lost, airborne, airborne_now, moving, q, min_q, ok_q, low_since, degraded, t, debounce,
                degrade, recover):  # pragma: no cover
    """One tick's array work of the link failsafe when no drone is lost or back (`codes == lost_code`
    is `lost`): `airborne_now` = airborne; quality below `min_q` (not lost) for `debounce` s
    (`low_since` updated: start, NaN when not low) -> `degrade` (not degraded yet); degraded (or
    degrading) with quality >= `ok_q` -> `recover`. Returns (lost flips, moving, degrades, recoveries);
    with a flip only the flips are counted and nothing is written."""
    n = codes.size
    flips = 0
    for i in range(n):
        flips += (codes[i] == lost_code) != lost[i]
    if flips:
        return flips, 0, 0, 0
    n_moving = 0
    degrades = 0
    recoveries = 0
    for i in range(n):
        airborne_now[i] = airborne[codes[i]]
        n_moving += moving[i]
        low = q[i] < min_q and not lost[i]
        if not low:
            low_since[i] = np.nan
        elif np.isnan(low_since[i]):
            low_since[i] = t
        degrade[i] = low and not degraded[i] and t - low_since[i] >= debounce
        recover[i] = (degraded[i] or degrade[i]) and q[i] >= ok_q
        degrades += degrade[i]
        recoveries += recover[i]
    return flips, n_moving, degrades, recoveries


class LinkFailsafe(Failsafe):
    kind = "link"

    def __init__(self, fleet: Fleet, hooks: SafetyHooks, cfg: LinkConfig) -> None:
        super().__init__(fleet, hooks)
        self.cfg = cfg
        self.lost = np.zeros(self.n, dtype=bool)
        self.t_lost = np.zeros(self.n)
        self.was_airborne = fleet.states.mask(AIRBORNE)
        self.low_since = np.full(self.n, np.nan)
        self.degraded = np.zeros(self.n, dtype=bool)
        self.moving = np.zeros(self.n, dtype=bool)  # reconnected airborne: flying to a clear point to land
        self.goal = np.zeros((self.n, 3))
        self._airborne = state_table(AIRBORNE)
        self._was_airborne = self.was_airborne.copy()  # the kernel's output: next tick's `was_airborne`
        self._degrade, self._recover = np.zeros(self.n, dtype=bool), np.zeros(self.n, dtype=bool)

    def step(self, fleet: Fleet) -> None:
        t = fleet.clock.now()
        states = fleet.states
        c = self.cfg
        q = self.hooks.telemetry(fleet).link_quality
        flips, moving, degrades, recoveries = link_kernel(
            states.codes, LOST_CODE, self.lost, self._airborne, self._was_airborne, self.moving, q, c.min_quality,
            min(1.0, c.min_quality + 0.1), self.low_since, self.degraded, t, c.debounce, self._degrade, self._recover)
        if flips:  # lost or back this tick: the link-quality work below sees the new `lost`
            self._flip(fleet, t)
            self.was_airborne = states.mask(AIRBORNE)
        else:  # the kernel wrote this tick's airborne mask into the spare array
            self.was_airborne, self._was_airborne = self._was_airborne, self.was_airborne
        if moving or flips:  # (a drone back in the air this tick may be moving now)
            for i in map(int, self.moving.nonzero()[0]):
                self._advance(fleet, i)
        if flips:
            self._quality(t, q)
        elif degrades or recoveries:
            self._report_quality(q, self._degrade, self._recover)

    def _flip(self, fleet: Fleet, t: float) -> None:
        """Report drones lost or back this tick."""
        states = fleet.states
        for i in (states.mask(State.LOST) != self.lost).nonzero()[0].tolist():
            s = states[i]
            if s == State.LOST and not self.lost[i]:
                self.lost[i] = True
                self.t_lost[i] = t
                self.hooks.mark_unavailable(i, "link_lost")
                flying = bool(self.was_airborne[i])
                text = ("lost while airborne: the firmware levels out after 0.5 s and stops its motors after 2 s; "
                        "its work is reassigned" if flying else "lost on the ground; its work is reassigned")
                self.fire(i, "link_report", text)
            elif s != State.LOST and self.lost[i]:
                self.lost[i] = False
                self.hooks.mark_available(i, "link_lost")
                est = fleet.estimate
                # where the estimate puts it, also when mocap is lost too (the filter coasts, invalid
                # but still the best guess): a drone up there must not be left idle to fall (soak's cf2)
                z = float(est.position[i, 2]) if est is not None and np.isfinite(est.position[i, 2]) else 0.0
                if s == State.IDLE and z > self.cfg.airborne_height:
                    # still up (the firmware levelled it): a new command, never the old one -
                    # take control where it is and land it (clear of drones on the floor)
                    self._take_control(fleet, i, z, t)
                else:
                    self.fire(i, "link_restored", f"link back after {t - self.t_lost[i]:.2f} s; drone idle, "
                              "old commands dropped; it needs a new take-off", "info")

    def _quality(self, t: float, q: np.ndarray) -> None:
        """Link quality below `min_quality` for `debounce` s, and back (what `link_kernel` does)."""
        low = (q < self.cfg.min_quality) & ~self.lost
        self.low_since[low & np.isnan(self.low_since)] = t
        self.low_since[~low] = np.nan
        degrade = low & ~self.degraded & (t - self.low_since >= self.cfg.debounce)
        recover = (self.degraded | degrade) & (q >= min(1.0, self.cfg.min_quality + 0.1))
        self._report_quality(q, degrade, recover)

    def _report_quality(self, q: np.ndarray, degrade: np.ndarray, recover: np.ndarray) -> None:
        for i in map(int, degrade.nonzero()[0]):
            self.degraded[i] = True
            self.fire(i, "link_degraded", f"link quality {q[i]:.2f} below {self.cfg.min_quality:g} "
                      f"for {self.cfg.debounce:g} s", "warning")
        for i in map(int, recover.nonzero()[0]):
            self.degraded[i] = False
            self.fire(i, "link_quality_ok", f"link quality back to {q[i]:.2f}", "info")

    def _take_control(self, fleet: Fleet, i: int, z: float, t: float) -> None:
        assert fleet.estimate is not None  # called for an airborne estimate only
        p = fleet.estimate.position[i]
        fleet.takeoff(i, max(z, 0.1), source=self.source)  # already at that height: hovering from the next tick
        outage = f"link back after {t - self.t_lost[i]:.2f} s with the drone still airborne at {z:.2f} m"
        if floor_free_below(fleet, i, p[:2]) or not self.hooks.claim(i, self.kind):
            fleet.land(i, source=self.source)
            self.fire(i, "link_restored", f"{outage}: landing it under control (old commands dropped)", "warning")
            return
        xy = clear_spot(fleet, i, p[:2], self.source, height=max(z, 0.3))
        if xy is None:  # nowhere clear to land: hold, and the operator decides
            self.hooks.release(i, self.kind)
            self.fire(i, "link_restored", f"{outage}: a drone lies on the floor below and no landing spot clear of it "
                      "is reachable: holding at its height, handed to the operator (old commands dropped)", "critical")
            return
        self.goal[i] = [xy[0], xy[1], max(z, 0.3)]
        self.moving[i] = True
        self.hooks.mark_unavailable(i, "link_landing")
        self.fire(i, "link_restored", f"{outage}: a drone lies on the floor below; flying to "
                  f"{np.round(xy, 2).tolist()} clear of it to land (old commands dropped)", "warning")

    def _advance(self, fleet: Fleet, i: int) -> None:
        """A reconnected drone on its way to a clear landing point: goto, then land there."""
        s = fleet.states[i]
        if s not in AIRBORNE or not self.hooks.owns(i, self.kind):
            self.moving[i] = False  # landed, lost again, stopped, or a higher failsafe has it
            self.hooks.release(i, self.kind)
            self.hooks.mark_available(i, "link_landing")
            return
        assert fleet.estimate is not None  # failsafes act once the fleet has an estimate
        if s == State.HOVERING and np.linalg.norm(fleet.estimate.position[i, :2] - self.goal[i, :2]) < ARRIVED:
            fleet.land(i, source=self.source)
            self.fire(i, "link_land", "at a point clear of drones on the floor: landing", "info")
        elif s in (State.HOVERING, State.FLYING) and not np.allclose(fleet.targets[i], self.goal[i], atol=1e-6):
            try:
                fleet.goto(i, self.goal[i], task="failsafe:link", source=self.source)
            except (UserError, TransitionError, ValueError):
                self._refused(fleet, i)

    def _refused(self, fleet: Fleet, i: int) -> None:
        """The way to the clear point is refused: another clear point, else land if the floor below is
        clear, else hold and hand the drone to the operator (never land onto a drone on the floor)."""
        assert fleet.estimate is not None
        p = fleet.estimate.position[i]
        xy = clear_spot(fleet, i, p[:2], self.source, height=float(self.goal[i, 2]))
        if xy is not None:
            self.goal[i, :2] = xy
            try:
                fleet.goto(i, self.goal[i], task="failsafe:link", source=self.source)
                return
            except (UserError, TransitionError, ValueError):
                pass
        self.moving[i] = False
        self.hooks.mark_available(i, "link_landing")
        if floor_free_below(fleet, i, p[:2]):
            fleet.land(i, source=self.source)
            self.hooks.release(i, self.kind)
            self.fire(i, "link_land", "the way to the clear point is refused; the floor below is clear: landing here",
                      "warning")
            return
        fleet.hover(i, source=self.source)
        self.hooks.release(i, self.kind)
        self.fire(i, "link_hold", "no landing spot clear of the drones on the floor is reachable: holding, handed to "
                  "the operator", "critical")
