"""Mocap loss failsafe: coast, then hover on a dead-reckoned estimate, then land.

Short gaps are the estimator's job (its constant-velocity Kalman filter predicts through
them). Once a drone's last accepted pose is older than `gap_limit` while airborne, this
failsafe takes it over: the station estimate of that drone is replaced each tick by dead
reckoning on what the station commanded (thrust and attitude through the small-angle model
of eq. 6 with the hover thrust learnt while mocap was good, so mass errors cancel; linear
rotor drag; in `onboard` mode the velocity setpoint), the drone holds position on that
estimate for `hover_time`, then lands on it. Mocap coming back ends the dead reckoning (a
hovering drone then lands under mocap). After `max_blind_time` blind and still airborne
the motors are cut: the estimate can no longer be trusted.
It never lands onto a drone lying on the floor (landed, stopped, crashed): if one is within
the fleet's separation distance of the point below, the drone first flies at its height to
the nearest clear point the planner accepts (`landing.clear_spot`), then lands there; when no
such point is reachable it holds (phase HOLD, the alert says so), looks again every 0.5 s, and
once mocap is back it is handed to the operator, still holding.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from groundstation.control.attitude import body_to_world
from groundstation.control.config import G
from groundstation.core.errors import UserError
from groundstation.loop.fleet import Fleet
from groundstation.loop.statemachine import AIRBORNE, STEADY, State, TransitionError
from groundstation.safety.config import MocapLossConfig
from groundstation.safety.hooks import Failsafe, SafetyHooks, state_table
from groundstation.safety.landing import clear_spot, floor_free_below

NONE, HOVER, LAND, MOVE, HOLD = 0, 1, 2, 3, 4  # MOVE: flying to a landing point clear of drones on the floor;
# HOLD: a drone lies on the floor below and no clear landing point is reachable
RETRY = 0.5  # s between searches for a clear landing point while holding
ARRIVED = 0.15  # m, horizontal distance to the clear point that counts as arrived
FRESH = 0.05  # s: the hover thrust is learnt only on fresh poses (not while the filter coasts)
# m more clearance from drones on the floor while blind: a dead-reckoned landing drifted 0.47 m
# onto a drone lying 0.6 m from where the estimate put it (10,000-event soak)
BLIND_MARGIN = 0.3


def dead_reckon(pos: np.ndarray, vel: np.ndarray, roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray,
                thrust: np.ndarray, hover_thrust: np.ndarray, drag: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """One explicit step of the small-angle translational model (eq. 6), arrays over drones.

    Acceleration = (T / m_eff) * [tan(pitch), -tan(roll)] (body, eq. 14 to world) horizontally,
    T cos(roll) cos(pitch) / m_eff - g vertically, minus drag * v; m_eff = hover_thrust / g.
    The floor (z = 0) stops downward motion.
    """
    m_eff = np.maximum(hover_thrust, 1e-6) / G
    lift = thrust * np.cos(roll) * np.cos(pitch) / m_eff
    a_body = np.stack((lift * np.tan(pitch), -lift * np.tan(roll)), axis=1)
    acc = np.empty_like(vel)
    acc[:, :2] = body_to_world(a_body, yaw)
    acc[:, 2] = lift - G
    acc -= drag * vel
    v = vel + acc * dt
    p = pos + v * dt
    floor = p[:, 2] <= 0.0
    p[floor, 2] = 0.0
    v[floor, 2] = np.maximum(v[floor, 2], 0.0)
    return p, v


@njit(cache=True)
def mocap_kernel(codes, airborne, steady, pose_age, valid, velocity, blind, phase, learn, thrust, roll, pitch, a_min,
                 count, lift, hover_thrust, gap_limit, fresh_age, fire):  # pragma: no cover
    """One tick of the failsafe's array work. When `learn`: hover thrust (N) = low-passed vertical
    lift (`count`, `lift`, `hover_thrust` updated) of airborne drones seen `fresh_age` ago, not
    blind, with thrust, in level steady flight (hovering or cruising with |v_z| < 0.15 m/s):
    what the drone really needs to stay up, whatever its mass and motors; climbs and take-off
    transients are left out. `fire` = airborne, pose older than `gap_limit` (finite), not in
    the failsafe. Returns (fires, drones in the failsafe)."""
    fires = 0
    active = 0
    for i in range(codes.size):
        c = codes[i]
        if (learn and airborne[c] and valid[i] and pose_age[i] <= fresh_age and not blind[i] and thrust[i] > 0
                and steady[c] and np.abs(velocity[i, 2]) < 0.15):
            li = thrust[i] * np.cos(roll[i]) * np.cos(pitch[i])
            count[i] += 1
            if not np.isfinite(lift[i]):
                lift[i] = li
            else:  # running mean at first (no start-up bias), then a low-pass with time constant tau
                lift[i] += max(a_min, 1.0 / max(count[i], 1.0)) * (li - lift[i])
            hover_thrust[i] = lift[i]
        fire[i] = airborne[c] and not pose_age[i] <= gap_limit and phase[i] == NONE and np.isfinite(pose_age[i])
        fires += fire[i]
        active += phase[i] != NONE
    return fires, active


class MocapLossFailsafe(Failsafe):
    kind = "mocap_loss"

    def __init__(self, fleet: Fleet, hooks: SafetyHooks, cfg: MocapLossConfig) -> None:
        super().__init__(fleet, hooks)
        self.cfg = cfg
        n = self.n
        self.phase = np.zeros(n, dtype=int)
        self.t_fire = np.zeros(n)
        self.blind = np.zeros(n, dtype=bool)  # dead reckoning in charge of the estimate
        self.pos = np.zeros((n, 3))
        self.vel = np.zeros((n, 3))
        self.hover_thrust = np.full(n, fleet.control.total_mass * G)
        self._lift = np.full(n, np.nan)  # low-passed vertical thrust (N) in steady flight
        self._count = np.zeros(n)
        self.waiting: set[int] = set()  # failsafe over, unavailable until idle with mocap
        self.goal = np.zeros((n, 3))  # MOVE: the clear point (at flight height) it flies to
        self.t_try = np.zeros(n)  # HOLD: when a clear point was last looked for
        self._fires = np.zeros(n, dtype=bool)
        self._airborne, self._steady = state_table(AIRBORNE), state_table(STEADY)

    def step(self, fleet: Fleet) -> None:
        est, t, c = fleet.estimate, fleet.clock.now(), self.cfg
        if est is None:
            return
        cmd = fleet.command
        if cmd is not None and cmd.mode != "onboard":  # the hover thrust is learnt from attitude commands
            learn, thrust, roll, pitch = True, cmd.thrust, cmd.roll, cmd.pitch
        else:
            learn, thrust, roll, pitch = False, est.yaw, est.yaw, est.yaw  # not read
        fires, active = mocap_kernel(fleet.states.codes, self._airborne, self._steady, est.pose_age, est.valid,
                                     est.velocity, self.blind, self.phase, learn, thrust, roll, pitch,
                                     fleet.dt / c.hover_thrust_tau, self._count, self._lift, self.hover_thrust,
                                     c.gap_limit, FRESH, self._fires)
        if not (self.waiting or fires or active):
            return
        states = fleet.states
        seeing = est.pose_age <= c.gap_limit
        for i in [i for i in self.waiting if seeing[i] and states[i] == State.IDLE]:
            self.waiting.discard(i)
            self.hooks.mark_available(i, self.kind)
        for i in map(int, self._fires.nonzero()[0]):
            self._fire(fleet, i, t)
        active_i = (self.phase != NONE).nonzero()[0]
        if not len(active_i):
            return
        self._reckon(fleet, est, cmd, seeing)
        for i in map(int, active_i):
            self._advance(fleet, i, t, bool(seeing[i]))

    # ---- per drone in the failsafe (rare: a Python loop over those only) --------------------
    def _fire(self, fleet: Fleet, i: int, t: float) -> None:
        if not self.hooks.claim(i, self.kind):
            return
        est = fleet.estimate
        assert est is not None  # failsafes act once the fleet has an estimate
        self.t_fire[i] = t
        self.blind[i] = True
        self.pos[i] = est.position[i]
        self.vel[i] = est.velocity[i]
        self.hooks.mark_unavailable(i, self.kind)
        age = float(est.pose_age[i])
        s = fleet.states[i]
        below = s in (State.HOVERING, State.FLYING) and not floor_free_below(fleet, i, self.pos[i, :2], BLIND_MARGIN)
        if below and self._move(fleet, i):
            self.fire(i, "mocap_lost", f"no mocap pose for {age:.2f} s: a drone lies on the floor below; flying on the "
                      f"estimate to {np.round(self.goal[i, :2], 2).tolist()} clear of it, then landing")
        elif below:
            self._hold(fleet, i, t)
            self.fire(i, "mocap_lost", f"no mocap pose for {age:.2f} s: a drone lies on the floor below and no landing "
                      f"spot clear of it is reachable: holding on the estimate (motors cut after "
                      f"{self.cfg.max_blind_time:g} s blind)")
        elif s in (State.HOVERING, State.FLYING):
            self.hover(fleet, i)
            self.phase[i] = HOVER
            self.fire(i, "mocap_lost", f"no mocap pose for {age:.2f} s: holding on the estimate, "
                      f"landing in {self.cfg.hover_time:g} s")
        else:  # taking off or already landing: land now
            if s == State.TAKING_OFF:
                self.land(fleet, i)
            self.phase[i] = LAND
            self.fire(i, "mocap_lost", f"no mocap pose for {age:.2f} s while {s.value}: landing on the estimate")

    def _reckon(self, fleet: Fleet, est, cmd, seeing: np.ndarray) -> None:
        """Replace the estimate of blind drones by dead reckoning (vectorised over them)."""
        b = (self.blind & ~seeing).nonzero()[0]
        if not len(b) or cmd is None:
            return
        dt = fleet.dt
        if cmd.mode == "onboard":
            v = cmd.velocity_setpoint[b].copy()
            p = self.pos[b] + v * dt
            p[:, 2] = np.maximum(p[:, 2], 0.0)
        else:
            bias = np.where(self.phase[b] == LAND, 1.0 + self.cfg.land_lift_bias, 1.0)
            p, v = dead_reckon(self.pos[b], self.vel[b], cmd.roll[b], cmd.pitch[b], est.yaw[b], cmd.thrust[b] * bias,
                               self.hover_thrust[b], self.cfg.drag, dt)
        self.pos[b], self.vel[b] = p, v
        est.position[b] = p
        est.velocity[b] = v
        est.valid[b] = True
        x = fleet.estimator.x  # keep the filter's prediction on the dead-reckoned state
        x[b, :, 0] = p
        x[b, :, 1] = v

    def _advance(self, fleet: Fleet, i: int, t: float, seeing: bool) -> None:
        s = fleet.states[i]
        if s not in AIRBORNE or not self.hooks.owns(i, self.kind):
            self._finish(i)
            return
        if seeing and self.blind[i]:
            self.blind[i] = False
            if self.phase[i] in (LAND, MOVE):  # planned on the dead-reckoned estimate: again from where mocap sees it
                self._replan(fleet, i, t)
            elif self.phase[i] in (HOVER, HOLD):
                self._land_clear(fleet, i, t)
            if self.phase[i] == HOLD:  # still nowhere clear to land: the operator decides, the drone holds
                self.fire(i, "mocap_recovered", f"mocap back after {t - self.t_fire[i]:.2f} s; no landing spot clear "
                          "of the drones on the floor is reachable: holding, handed to the operator", "warning")
                self._finish(i)
                return
            self.fire(i, "mocap_recovered", f"mocap back after {t - self.t_fire[i]:.2f} s: landing under mocap"
                      + (" clear of a drone on the floor" if self.phase[i] == MOVE else ""), "warning")
            return
        if self.blind[i] and t - self.t_fire[i] >= self.cfg.max_blind_time:
            fleet.estop(i, source=self.source)
            self.fire(i, "mocap_blind_cut", f"still airborne after {self.cfg.max_blind_time:g} s without mocap: motors cut")
            self._finish(i)
            return
        ph = self.phase[i]
        if ph == HOLD:
            if s == State.FLYING:  # someone commanded it: the failsafe keeps it
                self.hover(fleet, i)
            if t - self.t_try[i] >= RETRY:
                self.t_try[i] = t
                if self._land_clear(fleet, i, t):
                    self.fire(i, "mocap_land", "the floor below is clear now: landing on the dead-reckoned estimate")
                elif self.phase[i] == MOVE:
                    self.fire(i, "mocap_lost", f"a landing spot clear of the drones on the floor is reachable now: "
                              f"flying on the estimate to {np.round(self.goal[i, :2], 2).tolist()}, then landing")
        elif ph == HOVER:
            if t - self.t_fire[i] >= self.cfg.hover_time:
                if self._land_clear(fleet, i, t):
                    self.fire(i, "mocap_land", "landing on the dead-reckoned estimate" if self.blind[i] else "landing")
            elif s == State.FLYING:  # someone commanded it: the failsafe keeps it
                self.hover(fleet, i)
        elif ph == MOVE:
            assert fleet.estimate is not None  # failsafes act once the fleet has an estimate
            p = fleet.estimate.position[i]
            if s == State.HOVERING and np.linalg.norm(p[:2] - self.goal[i, :2]) < ARRIVED:
                self.land(fleet, i)
                self.phase[i] = LAND
                self.fire(i, "mocap_land", "at a point clear of drones on the floor: landing"
                          + (" on the dead-reckoned estimate" if self.blind[i] else ""))
            elif s in (State.HOVERING, State.FLYING) and not np.allclose(fleet.targets[i], self.goal[i], atol=1e-6):
                if not self._move(fleet, i):  # re-commanded by someone else, or held: resume; no way there: hold
                    self._land_clear(fleet, i, t)
        elif ph == LAND and s != State.LANDING:
            if s in (State.HOVERING, State.FLYING):
                self._land_clear(fleet, i, t)
            else:
                self.land(fleet, i)

    def _move(self, fleet: Fleet, i: int) -> bool:
        """Fly at the current height to the nearest point clear of drones on the floor (phase
        MOVE); False if the fleet refuses the path."""
        assert fleet.estimate is not None  # failsafes act once the fleet has an estimate
        p = fleet.estimate.position[i]
        xy = clear_spot(fleet, i, p[:2], self.source, margin=self._margin(i))
        if xy is None:
            return False
        goal = np.array([xy[0], xy[1], max(float(p[2]), 0.3)])
        try:
            fleet.goto(i, goal, task="failsafe:mocap_loss", source=self.source)
        except (UserError, TransitionError, ValueError):
            return False
        self.goal[i] = goal
        self.phase[i] = MOVE
        return True

    def _land_clear(self, fleet: Fleet, i: int, t: float) -> bool:
        """Land where the drone is if the floor below is clear (True), else fly to a clear point
        first (phase MOVE), else hold (phase HOLD: never land onto a drone on the floor)."""
        assert fleet.estimate is not None  # failsafes act once the fleet has an estimate
        if floor_free_below(fleet, i, fleet.estimate.position[i, :2], self._margin(i)):
            self.land(fleet, i)
            self.phase[i] = LAND
            return True
        if self._move(fleet, i):
            return False
        if self.phase[i] != HOLD:
            self._hold(fleet, i, t)
            self.fire(i, "mocap_hold", "a drone lies on the floor below and no landing spot clear of it is reachable: "
                      "holding" + (" on the dead-reckoned estimate" if self.blind[i] else ""))
        return False

    def _margin(self, i: int) -> float:
        return BLIND_MARGIN if self.blind[i] else 0.0

    def _replan(self, fleet: Fleet, i: int, t: float) -> None:
        """Mocap is back during a landing or a move planned on the dead-reckoned estimate (the
        drone may be 0.5 m from where it was thought to be): land straight down from where it
        is if the floor below is clear (a landing is planned again: a landing drone must not
        slide along the floor to the old spot, the soak's cf6 did, into a drone lying there),
        else give the landing up (a go-around) and land clear of the drones on the floor."""
        assert fleet.estimate is not None  # failsafes act once the fleet has an estimate
        if fleet.states[i] == State.LANDING:  # (`_land_clear` lands or moves a drone in the air)
            try:
                if floor_free_below(fleet, i, fleet.estimate.position[i, :2]):
                    fleet.land(i, source=self.source)  # planned again: straight down from here
                    self.phase[i] = LAND
                    return
                fleet.hover(i, source=self.source)
            except (UserError, TransitionError):
                return
        self._land_clear(fleet, i, t)

    def _hold(self, fleet: Fleet, i: int, t: float) -> None:
        self.hover(fleet, i)
        self.phase[i] = HOLD
        self.t_try[i] = t

    def _finish(self, i: int) -> None:
        """Failsafe over (landed, cut or taken over); available again once idle and seeing."""
        self.phase[i] = NONE
        self.blind[i] = False
        self.hooks.release(i, self.kind)
        self.waiting.add(int(i))
