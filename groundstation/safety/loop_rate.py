"""The control loop's own health: an alert when a wall-paced loop keeps missing its deadlines.

A fleet too big for the machine (or a machine too busy) makes every tick late: commands,
failsafes and setpoints then all run slower than the configured rate. `LoopRateMonitor`
looks at the clock's missed deadlines once per second of station time and raises a
`loop_overrun` warning when more than `MISSED_FRACTION` of the ticks were late (again at
most every `REPEAT` s while it lasts), then `loop_rate_ok` once a second has at most
`RECOVERED_FRACTION` of them late.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from groundstation.loop.fleet import Fleet

MISSED_FRACTION = 0.2
RECOVERED_FRACTION = 0.05  # at most this many late ticks in a second: on time again
REPEAT = 30.0  # s between repeated alerts while the loop stays late


class LoopRateMonitor:
    """Fleet listener: compare missed deadlines to ticks every second (wall-paced clocks only)."""

    def __init__(self) -> None:
        self._t0: float | None = None
        self._missed0 = 0
        self._ticks0 = 0
        self._alerted_at = -float("inf")
        self.late = False

    def __call__(self, fleet: Fleet) -> None:
        clock = fleet.clock
        if not getattr(clock, "realtime", False):
            return
        t = clock.now()
        if self._t0 is None:
            self._t0, self._missed0, self._ticks0 = t, clock.missed, fleet.tick_count
            return
        if t - self._t0 < 1.0:
            return
        missed, ticks = clock.missed - self._missed0, fleet.tick_count - self._ticks0
        self._t0, self._missed0, self._ticks0 = t, clock.missed, fleet.tick_count
        if ticks and missed > MISSED_FRACTION * ticks:
            if t - self._alerted_at >= REPEAT:
                self._alerted_at = t
                rate = 1.0 / fleet.dt
                fleet.alert(None, "loop_overrun", f"the control loop missed {missed} of its last {ticks} deadlines "
                            f"at {rate:g} Hz (tick p99 {fleet.stats.p99_ms():.1f} ms, budget {fleet.dt * 1e3:.1f} ms): "
                            "fewer drones, a lower [station] rate or priority = \"realtime\"", "warning")
            self.late = True
        elif self.late and missed <= RECOVERED_FRACTION * ticks:
            self.late = False
            self._alerted_at = -float("inf")
            fleet.alert(None, "loop_rate_ok", f"the control loop keeps its {1.0 / fleet.dt:g} Hz again", "info")
