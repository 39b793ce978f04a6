"""Low-battery failsafe: take no new work, fly back to a landing spot, land.

The measured voltage is low-passed (load spikes sag it for a moment). Below `low_v` an
airborne drone is marked unavailable (the group system reassigns its work), flies at its
current height to its landing spot (the nearest configured spot no other drone is using, or
its start position) and lands there. Below `critical_v` it lands where it is, unless an
obstacle lies underneath. It becomes available again once idle above `recover_v` (a new battery).
Landing spots are moved clear of drones lying on the floor to a point the planner accepts
(`landing.clear_spot`); when none is reachable and a drone lies below, the drone holds (phase
HOLD, the alert says so) and looks again every 0.5 s; it never lands onto another drone.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from groundstation.core.errors import UserError
from groundstation.loop.fleet import Fleet
from groundstation.loop.statemachine import AIRBORNE, State, TransitionError
from groundstation.safety.config import BatteryConfig
from groundstation.safety.hooks import Failsafe, SafetyHooks, state_table
from groundstation.safety.landing import clear_spot, floor_free_below

NONE, RETURN, LAND, DONE, WAIT, HOLD = 0, 1, 2, 3, 4, 5  # WAIT: low, but a higher failsafe has the drone;
# HOLD: no landing spot clear of the drones on the floor is reachable, and one lies below
RETRY = 0.5  # s between searches for a landing spot while holding
ARRIVED = 0.15  # m, horizontal distance to the spot that counts as arrived


@njit(cache=True)
def battery_kernel(v, filtered, a, codes, airborne, phase, low_v, fire):  # pragma: no cover
    """Low-pass the measured voltages `v` into `filtered` (factor `a`; the first value as is;
    non-finite or non-positive readings skipped); `fire` = airborne, filtered below `low_v`, not
    in the failsafe. Returns (fires, drones in the failsafe)."""
    fires = 0
    active = 0
    for i in range(v.size):
        if not np.isfinite(filtered[i]):
            filtered[i] = v[i]
        elif np.isfinite(v[i]) and v[i] > 0:
            filtered[i] += a * (v[i] - filtered[i])
        fire[i] = airborne[codes[i]] and filtered[i] < low_v and phase[i] == NONE
        fires += fire[i]
        active += phase[i] != NONE
    return fires, active


class LowBatteryFailsafe(Failsafe):
    kind = "battery"

    def __init__(self, fleet: Fleet, hooks: SafetyHooks, cfg: BatteryConfig) -> None:
        super().__init__(fleet, hooks)
        self.cfg = cfg
        self.phase = np.zeros(self.n, dtype=int)
        self.filtered = np.full(self.n, np.nan)
        self.spot = np.zeros((self.n, 3))
        self.starts = np.array([d.start for d in fleet.cfg.drones], dtype=float)
        self.spots = np.array(cfg.landing_spots, dtype=float).reshape(-1, 2)
        self.resumes = np.zeros(self.n, dtype=int)
        self.t_try = np.zeros(self.n)
        self._fires = np.zeros(self.n, dtype=bool)
        self._airborne = state_table(AIRBORNE)

    def step(self, fleet: Fleet) -> None:
        fires, active = battery_kernel(self.hooks.telemetry(fleet).battery_v, self.filtered,
                                       min(1.0, fleet.dt / self.cfg.filter_tau), fleet.states.codes, self._airborne,
                                       self.phase, self.cfg.low_v, self._fires)
        if fires:  # one a tick: each plans a way to a landing spot (~2-5 ms), and drones flown
            # together run low together; the others are still below the threshold the next tick
            self._fire(fleet, int(self._fires.argmax()))
            active = np.count_nonzero(self.phase != NONE)
        if active:
            for i in (self.phase != NONE).nonzero()[0]:
                self._advance(fleet, int(i))

    def _fire(self, fleet: Fleet, i: int) -> None:
        if not self.hooks.claim(i, self.kind):
            # a higher-priority failsafe (mocap loss, geofence) has the drone: announce the low
            # battery now, take no new work, and take over when it lets go (WAIT)
            self.hooks.mark_unavailable(i, self.kind)
            self.phase[i] = WAIT
            self.fire(i, "battery_low", f"battery {self.filtered[i]:.2f} V: the {self.hooks.owner[i]} failsafe has "
                      "the drone; the battery failsafe takes over if it lets go in the air", "warning")
            return
        self.hooks.mark_unavailable(i, self.kind)
        self.resumes[i] = 0
        critical = self.filtered[i] < self.cfg.critical_v
        p = fleet.position(i)
        s = fleet.states[i]
        volts = f"{self.filtered[i]:.2f} V"
        can_fly = s in (State.HOVERING, State.FLYING)
        free_below = self._floor_free(fleet, i, p)
        if not can_fly or (critical and free_below and self._clear_below(fleet, p)):
            self._land_here(fleet, i)
            self.fire(i, "battery_critical" if critical else "battery_low", f"battery {volts}: landing where it is")
            return
        # critical over a wreck or landed drone: fly the short way to a free spot first
        xy = self._clear_of_floor(i, p[:2]) if critical else self._choose_spot(i, p)
        if xy is not None:
            self.spot[i] = np.array([xy[0], xy[1], p[2]])
            if self._go(fleet, i, p):
                self.phase[i] = RETURN
                self.fire(i, "battery_low", f"battery {volts}: returning to {np.round(self.spot[i, :2], 2).tolist()} "
                          "to land", "warning")
                return
        self._no_spot(fleet, i, p, f"battery {volts}", "battery_critical" if critical else "battery_low")

    def _no_spot(self, fleet: Fleet, i: int, p: np.ndarray, why: str, kind: str) -> None:
        """No landing spot is reachable: land here if the floor below is clear, else hold (HOLD)."""
        if self._floor_free(fleet, i, p) and self._clear_below(fleet, p):
            self._land_here(fleet, i)
            self.fire(i, kind, f"{why}: no landing spot is reachable; the floor below is clear: landing where it is")
            return
        self.hover(fleet, i)
        self.phase[i] = HOLD
        self.t_try[i] = fleet.clock.now()
        self.fire(i, kind, f"{why}: no landing spot clear of the drones on the floor is reachable and one lies "
                  "below: holding (looking again every 0.5 s)")

    def _choose_spot(self, i: int, p: np.ndarray) -> np.ndarray | None:
        """The landing spot (x, y) of drone i: the nearest free configured spot or its start, moved
        clear of drones on the floor to a reachable point; None when none is reachable."""
        xy = self.starts[i, :2]
        if len(self.spots):
            taken = [tuple(self.spot[j, :2]) for j in (self.phase != NONE).nonzero()[0] if j != i]
            free = [s for s in self.spots if tuple(s) not in taken]
            if free:
                free_a = np.array(free)
                xy = free_a[np.argmin(np.linalg.norm(free_a - p[:2], axis=1))]
        return self._clear_of_floor(i, xy)

    def _clear_of_floor(self, i: int, xy: np.ndarray) -> np.ndarray | None:
        """`xy` moved to the nearest reachable point >= the fleet's separation from wrecks and landed
        drones (None: there is none)."""
        return clear_spot(self.fleet, i, xy, self.source)

    def _floor_free(self, fleet: Fleet, i: int, p: np.ndarray) -> bool:
        """No wreck or landed drone within the separation distance of the point below `p`."""
        return floor_free_below(fleet, i, p[:2])

    def _retry(self, fleet: Fleet, i: int) -> None:
        """HOLD: land once the floor below is clear, or fly to a landing spot once one is reachable."""
        p = fleet.position(i)
        if self._floor_free(fleet, i, p) and self._clear_below(fleet, p):
            self._land_here(fleet, i)
            self.fire(i, "battery_land", "the floor below is clear now: landing where it is", "warning")
            return
        xy = self._choose_spot(i, p)
        if xy is None:
            return
        self.spot[i] = np.array([xy[0], xy[1], p[2]])
        if self._go(fleet, i, p):
            self.phase[i] = RETURN
            self.fire(i, "battery_low", f"a landing spot is reachable now: flying to "
                      f"{np.round(self.spot[i, :2], 2).tolist()} to land", "warning")

    def _go(self, fleet: Fleet, i: int, p: np.ndarray) -> bool:
        """Fly to the spot at the current height; False if the fleet refuses the path."""
        goal = self.spot[i].copy()
        goal[2] = max(p[2], 0.3)
        try:
            fleet.goto(i, goal, task="failsafe:battery", source=self.source)
        except (UserError, TransitionError, ValueError):
            return False
        self.spot[i] = goal
        return True

    @staticmethod
    def _clear_below(fleet: Fleet, p: np.ndarray) -> bool:
        """No obstacle between the drone and the floor (2-D obstacles are full-height pillars)."""
        arena = fleet.cfg.arena
        if arena.dim == 2:
            return not bool(arena.in_obstacle(p[:2]))
        column = np.column_stack((np.full(20, p[0]), np.full(20, p[1]), np.linspace(0.0, p[2], 20)))
        return not bool(arena.in_obstacle(column).any())

    def _land_here(self, fleet: Fleet, i: int) -> None:
        if fleet.states[i] in (State.TAKING_OFF, State.HOVERING, State.FLYING):
            self.land(fleet, i)
        self.phase[i] = LAND

    def _advance(self, fleet: Fleet, i: int) -> None:
        s = fleet.states[i]
        ph = self.phase[i]
        if ph == WAIT:
            if s not in AIRBORNE:
                self.phase[i] = DONE  # the higher failsafe landed (or stopped) it
            elif self.hooks.owner[i] is None:
                self.phase[i] = NONE  # let go in the air: `step` fires the battery failsafe now
                if self.filtered[i] >= self.cfg.low_v:
                    self.hooks.mark_available(i, self.kind)
            return
        if ph == DONE:
            if s == State.IDLE and self.filtered[i] >= self.cfg.recover_v:
                self.phase[i] = NONE
                self.hooks.mark_available(i, self.kind)
            return
        if s not in AIRBORNE:
            self.phase[i] = DONE  # landed, stopped or lost
            self.hooks.release(i, self.kind)
            return
        if not self.hooks.owns(i, self.kind):
            if not self.hooks.claim(i, self.kind):
                return  # a higher failsafe (geofence, mocap loss) has it for now
            self.resumes[i] += 1
            self.fire(i, "battery_resume", "battery failsafe resumes after a higher-priority failsafe", "info")
            p = fleet.position(i)
            if ph == RETURN:
                if self.resumes[i] > 2 and self._clear_below(fleet, p) and self._floor_free(fleet, i, p):
                    self._land_here(fleet, i)  # the way back keeps being taken over: land here
                elif not self._go(fleet, i, p):
                    self._no_spot(fleet, i, p, "the way back is refused", "battery_low")
            elif ph == HOLD:
                self.hover(fleet, i)
            return
        if ph == RETURN:
            p = fleet.position(i)
            if self.filtered[i] < self.cfg.critical_v and self._clear_below(fleet, p) and self._floor_free(fleet, i, p):
                self._land_here(fleet, i)
                self.fire(i, "battery_critical", f"battery {self.filtered[i]:.2f} V on the way back: landing where it is")
            elif s == State.HOVERING and np.linalg.norm(p[:2] - self.spot[i, :2]) < ARRIVED:
                self.land(fleet, i)
                self.phase[i] = LAND
                self.fire(i, "battery_land", "at the landing spot: landing", "info")
            elif not np.allclose(fleet.targets[i], self.spot[i], atol=1e-6):
                if not self._go(fleet, i, p):  # re-commanded by someone else, or held: resume
                    self._no_spot(fleet, i, p, "the way to the landing spot is refused", "battery_low")
        elif ph == HOLD:
            if s == State.FLYING:  # someone commanded it: the failsafe keeps it
                self.hover(fleet, i)
            t = fleet.clock.now()
            if t - self.t_try[i] >= RETRY:
                self.t_try[i] = t
                self._retry(fleet, i)
        elif ph == LAND and s != State.LANDING:
            self._land_here(fleet, i)
