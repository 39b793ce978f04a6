"""Injected clocks: the one place time comes from.

`WallClock` for real flight. `SimClock` for simulation: time only moves when someone
sleeps, and every `sleep_until` first advances the listeners (the simulator) to the new
time, so the fleet loop runs in lockstep with the physics, as fast as the CPU allows and
deterministically. `SimClock(realtime=True)` paces the same lockstep to the wall clock.
"""
from __future__ import annotations

import threading
import time
from typing import Callable, Protocol


class Clock(Protocol):
    """What the fleet loop uses of a clock."""

    realtime: bool  # paced to the wall clock (a lockstep simulation is not: it runs flat out)
    missed: int  # deadlines `sleep_until` was called after

    def now(self) -> float:
        """Seconds since an arbitrary epoch (monotonic)."""

    def sleep_until(self, t: float, wake: threading.Event | None = None) -> bool:
        """Return False once `now() >= t`; True early (time not moved on) if `wake` is set while
        waiting for the wall clock (the loop then applies an emergency stop and waits again)."""

    def resync(self) -> None:
        """Anchor the pacing at this moment (called when a loop (re)starts)."""

    def wall_of(self, t: float) -> float:
        """The monotonic wall time (s) at which station time `t` is (was) reached (realtime clocks)."""


class WallClock:
    """Monotonic wall time; `sleep_until` sleeps. `missed` counts calls made after their deadline."""

    def __init__(self) -> None:
        self.missed = 0
        self.realtime = True

    def now(self) -> float:
        return time.monotonic()

    def resync(self) -> None:
        """Nothing to anchor: wall time is the pacing."""

    def wall_of(self, t: float) -> float:
        return t

    def sleep_until(self, t: float, wake: threading.Event | None = None) -> bool:
        dt = t - time.monotonic()
        if dt <= 0:
            self.missed += 1
            return False
        if wake is None:
            time.sleep(dt)
            return False
        return wake.wait(dt)


class SimClock:
    """Simulated time starting at `start`; listeners are advanced before time moves on."""

    def __init__(self, start: float = 0.0, realtime: bool = False, speed: float = 1.0) -> None:
        self._t = float(start)
        self._listeners: list[Callable[[float], None]] = []
        self.realtime = realtime
        self.speed = speed
        self._wall0 = time.monotonic()
        self._sim0 = self._t
        self.missed = 0  # realtime only: ticks whose work overran the wall-clock deadline

    def add_listener(self, advance: Callable[[float], None]) -> None:
        """`advance(t)` is called with the new time on every `sleep_until` (e.g. sim.advance)."""
        self._listeners.append(advance)

    def now(self) -> float:
        return self._t

    def resync(self) -> None:
        """Realtime: anchor the pacing at this moment (call when (re)starting a loop)."""
        self._wall0, self._sim0 = time.monotonic(), self._t

    def wall_of(self, t: float) -> float:
        return self._wall0 + (t - self._sim0) / self.speed

    def sleep_until(self, t: float, wake: threading.Event | None = None) -> bool:
        if t <= self._t:
            return False
        if self.realtime:  # sleep first: the tick's messages leave while the loop sleeps, physics after
            wall_target = self._wall0 + (t - self._sim0) / self.speed
            dt = wall_target - time.monotonic()
            if dt > 0:
                if wake is None:
                    time.sleep(dt)
                elif wake.wait(dt):
                    return True
            else:
                self.missed += 1
                if dt < -0.1:  # far behind (a pause, a slow start): re-anchor, never race to catch up
                    self._wall0, self._sim0 = time.monotonic(), t
        for advance in self._listeners:
            advance(t)
        self._t = t
        return False
