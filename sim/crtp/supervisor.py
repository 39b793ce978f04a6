"""The firmware supervisor's state machine (crazyflie-firmware `supervisor.c`,
`supervisor_state_machine.c`): arming, flying / landed detection, tumble and crash,
emergency stop, and the `supervisor.info` bits cflib decodes.

A Crazyflie 2.1 (brushed) arms itself once its pre-flight checks pass (`AUTO_ARMING`); a
2.1 Brushless (`CONFIG_MOTORS_REQUIRE_ARMING`) waits for an arming request and disarms after
`supervisor.prefltTimeout` ms unarmed-in-flight-ready, or after landing
(`supervisor.landedTimeout` ms). Only a tumble (accelerometer z below 0.5 g for 1 s, or below
-0.2 g, upside down, for 0.1 s; free fall excepted) makes it "crashed"; hitting the floor
does not. Emergency stop and the commander watchdog timeout lock it until a reboot.
"""
from __future__ import annotations

from dataclasses import dataclass

# supervisor_state_machine.h
(PRE_NOT_PASSED, PRE_PASSED, READY, FLYING, LANDED, RESET, LEVEL_OUT, FREE_FALL, LOCKED, CRASHED) = (
    "preFlChecksNotPassed", "preFlChecksPassed", "readyToFly", "flying", "landed", "reset",
    "warningLevelOut", "exceptFreeFall", "locked", "crashed")
MOTORS_ALLOWED = (READY, FLYING, LEVEL_OUT, LANDED)

# supervisor.info bits (supervisor.c updateLogData)
CAN_BE_ARMED, IS_ARMED, AUTO_ARMED, CAN_FLY, IS_FLYING = 0x01, 0x02, 0x04, 0x08, 0x10
IS_TUMBLED, IS_LOCKED, IS_CRASHED = 0x20, 0x40, 0x80
HL_ACTIVE, HL_FINISHED, HL_DISABLED = 0x100, 0x200, 0x400

FLYING_HYSTERESIS_S = 2.0  # IS_FLYING_HYSTERESIS_THRESHOLD
TILT_ACC_Z, TILT_S = 0.5, 1.0  # SUPERVISOR_TUMBLE_CHECK_ACCEPTED_TILT_ACCZ / _TIME
UPSIDE_DOWN_ACC_Z, UPSIDE_DOWN_S = -0.2, 0.1
FREE_FALL_G = 0.1


@dataclass
class Inputs:
    """One supervisor step's inputs: motors above idle, body accelerometer (g), the commander
    watchdog (warning after 0.5 s, timeout after 2 s without setpoints while streaming),
    emergency stop requested, the physics' crash (collision / hard floor impact)."""

    thrust_over_idle: bool
    acc: tuple[float, float, float]
    wdt_warning: bool
    wdt_timeout: bool
    emergency_stop: bool
    world_crashed: bool


class Supervisor:
    """`update(now, inputs)` at the supervisor rate; `state`, `info()`, arming and recovery."""

    def __init__(self, auto_arming: bool = True) -> None:
        self.auto_arming = auto_arming
        self.state = PRE_NOT_PASSED
        self.armed = False
        self.crashed = False
        self.tumbled = False
        self.tumble_check = True
        self.preflight_timeout_s = 30.0
        self.landed_timeout_s = 3.0
        self._thrust_t: float | None = None
        self._tumble_t: float | None = None
        self._armed_t = 0.0
        self._landed_t: float | None = None

    # ---- requests (crtp_supervisor.c) -------------------------------------------------
    def can_arm(self) -> bool:
        return self.state == PRE_PASSED

    def request_arming(self, do_arm: bool) -> bool:
        """supervisorRequestArming: arming only from preFlChecksPassed; disarming always."""
        if do_arm == self.armed:
            return True
        if do_arm and not self.can_arm():
            return False
        self.armed = do_arm
        return True

    def request_recovery(self) -> bool:
        """supervisorRequestCrashRecovery: clears "crashed" unless still tumbled."""
        if not self.crashed:
            return True
        if self.tumbled:
            return False
        self.crashed = False
        return True

    @property
    def motors_allowed(self) -> bool:
        return self.state in MOTORS_ALLOWED

    @property
    def locked(self) -> bool:
        return self.state == LOCKED

    # ---- checks ------------------------------------------------------------------------
    def _is_flying(self, now: float, over_idle: bool) -> bool:
        if over_idle:
            self._thrust_t = now
        return self._thrust_t is not None and now - self._thrust_t < FLYING_HYSTERESIS_S

    def _is_tumbled(self, now: float, acc: tuple[float, float, float]) -> bool:
        ax, ay, az = acc
        if abs(ax) < FREE_FALL_G and abs(ay) < FREE_FALL_G and abs(az) < FREE_FALL_G:
            self._tumble_t = None
        if az < TILT_ACC_Z:
            if self._tumble_t is None:
                self._tumble_t = now
            held = now - self._tumble_t
            return (az < UPSIDE_DOWN_ACC_Z and held > UPSIDE_DOWN_S) or held > TILT_S
        self._tumble_t = None
        return False

    def update(self, now: float, u: Inputs) -> str:
        flying = self._is_flying(now, u.thrust_over_idle)
        self.tumbled = self._is_tumbled(now, u.acc) and self.tumble_check
        if u.world_crashed:
            self.crashed = True
        s = self.state
        new = s
        estop = u.emergency_stop
        preflight_timeout = s == READY and now - self._armed_t > self.preflight_timeout_s and not self.auto_arming
        landed_timeout = self._landed_t is not None and now - self._landed_t > self.landed_timeout_s
        if s == LOCKED:
            new = LOCKED
        elif estop:
            new = LOCKED
        elif s == PRE_NOT_PASSED:
            if not self.tumbled:
                new = PRE_PASSED
        elif s == PRE_PASSED:
            if self.tumbled:
                new = PRE_NOT_PASSED
            elif self.armed:
                new = READY
        elif s == READY:
            if self.tumbled or self.crashed:
                new = PRE_NOT_PASSED
            elif not self.armed or preflight_timeout:
                new = PRE_PASSED
            elif flying:
                new = FLYING
        elif s in (FLYING, LEVEL_OUT):
            if self.tumbled or self.crashed:
                new = CRASHED
            elif u.wdt_timeout and s == LEVEL_OUT:
                new = LOCKED
            elif not flying:
                new = LANDED
            elif u.wdt_warning:
                new = LEVEL_OUT
            else:
                new = FLYING
        elif s == LANDED:
            if self.tumbled or self.crashed:
                new = CRASHED
            elif flying:
                new = FLYING
            elif landed_timeout:
                new = RESET
        elif s == RESET:
            new = PRE_NOT_PASSED
        elif s == CRASHED:
            if not self.crashed:
                new = PRE_NOT_PASSED
        if new != s:
            self._transition(s, new, now)
        return self.state

    def _transition(self, old: str, new: str, now: float) -> None:
        """postTransitionActions."""
        self.state = new
        if new == READY:
            self._armed_t = now
        self._landed_t = now if new == LANDED else (self._landed_t if new in (LANDED, FLYING) else None)
        if new == FLYING:
            self._landed_t = None
        if new == CRASHED:
            self.crashed = True
        if new not in MOTORS_ALLOWED:
            self.armed = False
        if self.auto_arming and new == PRE_PASSED:
            self.armed = True
            self.state = PRE_PASSED  # armed now; readyToFly at the next step, as the firmware

    def info(self, hl_bits: int = 0) -> int:
        """The `supervisor.info` bitfield (updateLogData) plus the high-level commander's bits."""
        bits = hl_bits
        if self.can_arm():
            bits |= CAN_BE_ARMED
        if self.armed:
            bits |= IS_ARMED
        if self.auto_arming:
            bits |= AUTO_ARMED
        if self.motors_allowed:
            bits |= CAN_FLY
        if self.state in (FLYING, LEVEL_OUT):
            bits |= IS_FLYING
        if self.tumbled:
            bits |= IS_TUMBLED
        if self.state == LOCKED:
            bits |= IS_LOCKED
        if self.crashed:
            bits |= IS_CRASHED
        return bits
