"""A scripted flight: take off, fly the drones round the polygon of their start points, land.

The demo's script until the group system runs the full mission; also a smoke test of
the whole stack (driver, estimator, controller, state machine, bus, recording).
"""
from __future__ import annotations

import logging

import numpy as np

from groundstation.loop.fleet import Fleet
from groundstation.loop.statemachine import State

log = logging.getLogger(__name__)
SCRIPT = "script"  # the command source of scripted flights (loop/authority.py)


class PatternScript:
    """Fleet listener: take-off, `laps` x n legs to the next drone's start point, landing."""

    def __init__(self, fleet: Fleet, laps: int = 1) -> None:
        self.fleet = fleet
        starts = np.array([d.start for d in fleet.cfg.drones], dtype=float)
        starts[:, 2] = fleet.cfg.station.takeoff_height
        self.corners = starts
        self.legs = laps * len(starts)
        self.leg = 0
        self.phase = "takeoff"
        self.finished = False

    def __call__(self, fleet: Fleet) -> None:
        n = len(fleet.names)
        states = fleet.states
        if self.phase == "takeoff":
            for i in range(n):
                if states[i] == State.IDLE:
                    fleet.takeoff(i, source=SCRIPT)
            self.phase = "climb"
        elif self.phase == "climb" and all(s == State.HOVERING for s in states):
            self._next_leg()
        elif self.phase == "legs" and all(s == State.HOVERING for s in states):
            if self.leg < self.legs:
                self._next_leg()
            else:
                for i in range(n):
                    fleet.land(i, source=SCRIPT)
                self.phase = "landing"
        elif self.phase == "landing" and all(s == State.IDLE for s in states):
            self.phase = "done"
            self.finished = True
        if any(s in (State.EMERGENCY, State.LOST) for s in states):
            self.finished = True
            self.phase = "aborted"

    def _next_leg(self) -> None:
        self.leg += 1
        n = len(self.corners)
        for i in range(n):
            goal = self.corners[(i + self.leg) % n]
            self.fleet.goto(i, goal, task=f"leg {self.leg}", source=SCRIPT)
        self.phase = "legs"
        log.info("pattern leg %d of %d", self.leg, self.legs)
