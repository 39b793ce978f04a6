"""Phase lock of a paced loop's ticks to the motion-capture frames (issue 19).

On a fixed grid a tick picks a mocap frame up to one tick period after the frame arrived
(with frames and ticks both at 100 Hz and an unlucky phase, ~5 ms on every frame). When the
frames come at the loop's rate, or at a whole multiple or fraction of it, the loop moves its
ticks, a little each tick, until each starts `lead` s after a frame's arrival: the setpoint
that answers a frame leaves ~lead + the tick's work after it. The lead is what the frames'
own timing needs: the largest recent lateness of a frame against the frame period (a frame
later than the lead would be read one tick late), plus a small margin - ~0.2 ms for frames
on a perfect clock (the simulator's), ~1 ms for a feed jittering by +-0.4 ms. Until there
are enough frames to tell, LEAD. Frames at an unrelated rate (120 Hz under a 100 Hz loop),
no frames, or frames too irregular to lock to leave the grid alone. Pure arithmetic on
station times (s); the loop (fleet.py) applies the shift.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

LEAD = 0.0007  # s from a frame's arrival to the tick that uses it, until the frames' jitter is known
LEAD_MIN = 0.0002  # s: the least lead (a margin over the frames' measured lateness)
LEAD_MAX = 0.003  # s: the most (a feed that irregular is read a little late rather than a tick late)
JITTER_HISTORY = 100  # frames (1 s at 100 Hz) whose largest lateness sets the lead
GAIN = 0.5  # of the phase error corrected per tick
MAX_STEP = 0.1  # of the tick period: the most a tick moves (the controllers' dt stays within 10 %)
RATIO_TOLERANCE = 0.02  # frame period / tick period within 2 % of a whole number (or its inverse)
HISTORY = 15  # inter-arrival times the frame period is the median of


class PhaseLock:
    """`shift(t, arrival)` each tick: how much later (s, may be negative) the next tick should be."""

    def __init__(self, dt: float, lead: float = LEAD, gain: float = GAIN, max_step: float = MAX_STEP,
                 adaptive: bool = True) -> None:
        """`lead`: the fixed lead (adaptive False), or the first one until the frames' jitter is known."""
        self.dt, self.lead, self.gain, self.max_step = float(dt), float(lead), float(gain), float(max_step)
        self.adaptive = adaptive
        self._last = -math.inf
        self._gaps: deque[float] = deque(maxlen=HISTORY)
        self._late: deque[float] = deque(maxlen=JITTER_HISTORY)  # each new frame's gap beyond a whole period
        self.period = math.nan  # the frames' period (s), median of the recent gaps
        self.locked = False  # the frames' rate is a whole multiple or fraction of the loop's
        self.error = math.nan  # this tick's phase error (s): start - (arrival + lead), wrapped

    def shift(self, t: float, arrival: float) -> float:
        """Tick started at station time `t`; the newest frame it read arrived at `arrival` (s,
        -inf or NaN: none yet). Returns the shift of the next tick (0 when not locked)."""
        if not math.isfinite(arrival):
            return 0.0
        if arrival > self._last + 1e-6:
            if math.isfinite(self._last):
                gap = arrival - self._last
                self._gaps.append(gap)
                if len(self._gaps) >= 5:
                    self.period = float(np.median(self._gaps))
                    self.locked = lockable(self.period, self.dt)
                    if self.adaptive and self.locked:
                        self._note_lateness(gap)
            self._last = arrival
        if not self.locked:
            return 0.0
        wrap = min(self.period, self.dt)  # a tick shortly after *some* frame: phase modulo the shorter period
        e = (t - self._last - self.lead) % wrap
        if e > wrap / 2:
            e -= wrap  # just before an arrival: wait for it rather than take the previous frame
        self.error = e
        step = self.max_step * self.dt
        return float(min(max(-self.gain * e, -step), step))

    def _note_lateness(self, gap: float) -> None:
        """A new frame `gap` s after the previous one: how much later than a whole number of frame
        periods (a dropped frame is two periods, not lateness); the lead covers the largest."""
        p = self.period
        late = gap - max(round(gap / p), 1) * p
        self._late.append(abs(late))
        if len(self._late) >= 5:
            self.lead = min(LEAD_MIN + max(self._late), LEAD_MAX)


def lockable(period: float, dt: float) -> bool:
    """Frames every `period` s and ticks every `dt` s keep a fixed phase: one is a whole
    multiple of the other (within RATIO_TOLERANCE)."""
    if not (period > 0 and dt > 0):
        return False
    r = period / dt if period >= dt else dt / period
    return abs(r - round(r)) <= RATIO_TOLERANCE * round(r)
