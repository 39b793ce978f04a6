"""Fault schedule: which injected faults are active at a physics step, as per-drone arrays.

Faults are piecewise constant in time, so `SimWorld.advance` integrates in segments that
end exactly at fault start/end steps (`next_boundary`) and refreshes the arrays the kernel
reads (`arrays`) between segments.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.config import FaultSpec


@dataclass(frozen=True)
class ScheduledFault:
    spec: FaultSpec
    index: int  # drone index
    start: int  # first active physics step
    end: int  # first inactive step (huge for duration inf)


def to_steps(spec: FaultSpec, index: int, rate: int) -> ScheduledFault:
    start = int(math.ceil(spec.at * rate - 1e-6))
    end = 2**62 if math.isinf(spec.end) else max(int(math.ceil(spec.end * rate - 1e-6)), start + 1)
    return ScheduledFault(spec, index, start, end)


class FaultSchedule:
    """All faults of one world; `active(step)` lists those in force at that step.

    `faults` keeps every fault ever added (in order); the per-step queries scan only the live
    ones (not yet over, or over less than `grace` steps ago: the mocap asks about frames a few
    steps old), so a long run's thousands of past faults cost nothing per step."""

    def __init__(self, n: int, grace: int = 10_000) -> None:
        self.n = n
        self.grace = grace
        self.faults: list[ScheduledFault] = []
        self.live: list[ScheduledFault] = []
        self._kinds: set[str] = set()
        self._pruned_at = 0

    def add(self, f: ScheduledFault) -> None:
        self.faults.append(f)
        self.live.append(f)
        self._kinds.add(f.spec.kind)

    def has_kind(self, kind: str) -> bool:
        """Whether a fault of `kind` was ever added."""
        return kind in self._kinds

    def _live(self, step: int) -> list[ScheduledFault]:
        if step - self._pruned_at > self.grace:  # drop faults over for longer than the grace
            self._pruned_at = step
            self.live = [f for f in self.live if f.end > step - self.grace]
        return self.live

    def active(self, step: int) -> list[ScheduledFault]:
        return [f for f in self._live(step) if f.start <= step < f.end]

    def next_boundary(self, step: int) -> int:
        """First fault start or end strictly after `step` (2**62 when none)."""
        best = 2**62
        for f in self._live(step):
            for b in (f.start, f.end):
                if step < b < best:
                    best = b
        return best

    def magnitudes(self, kind: str, step: int) -> np.ndarray:
        """Per-drone magnitude of the active faults of `kind` (max if several; 0 if none)."""
        out = np.zeros(self.n)
        if kind not in self._kinds:
            return out
        for f in self._live(step):
            if f.spec.kind == kind and f.start <= step < f.end:
                out[f.index] = max(out[f.index], f.spec.magnitude)
        return out

    def arrays(self, step: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(health (n, 4) thrust factors, battery drop (n,) V, wind (n, 3) m/s) at `step`."""
        health = np.ones((self.n, 4))
        drop = np.zeros(self.n)
        wind = np.zeros((self.n, 3))
        for f in self.active(step):
            s = f.spec
            if s.kind == "motor_failure":
                health[f.index, s.motor - 1] *= 1.0 - s.magnitude
            elif s.kind == "battery_drop":
                drop[f.index] += s.magnitude
            elif s.kind == "gust":
                d = np.asarray(s.direction, dtype=float)
                wind[f.index] += s.magnitude * d / np.linalg.norm(d)
        return health, drop, wind
