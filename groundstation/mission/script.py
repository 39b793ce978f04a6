"""The full mission (report Fig. 17): take off, spread to the optimal coverage, serve the
event stream with the group system, land when every event is done or failed."""
from __future__ import annotations

import logging

import numpy as np

from groundstation.loop.fleet import Fleet
from groundstation.loop.statemachine import State

log = logging.getLogger(__name__)


class MissionScript:
    """Fleet listener driving the mission phases: takeoff -> serve -> landing -> done."""

    def __init__(self, station, settle: float = 2.0) -> None:
        self.station = station
        self.phase = "takeoff"
        self.finished = False
        self.settle = settle
        self._t_done: float | None = None
        self.tracks: list[np.ndarray] = []  # ground-truth positions, one (n, 3) row set per 10 ticks

    def __call__(self, fleet: Fleet) -> None:
        states = fleet.states
        t = fleet.clock.now()
        world = self.station.backend.world
        if world is not None and fleet.tick_count % 10 == 0:
            self.tracks.append(np.array(world.positions))
        if self.phase == "takeoff":
            for i, s in enumerate(states):
                if s == State.IDLE:
                    fleet.takeoff(i)
            self.phase = "climb"
        elif self.phase == "climb" and all(s == State.HOVERING for s in states):
            self.station.enable_group_system(True)
            self.phase = "serve"
            log.info("fleet airborne: group system enabled")
        elif self.phase == "serve" and self.station.group is not None and self.station.group.finished:
            if self._t_done is None:
                self._t_done = t
            if t - self._t_done >= self.settle:  # let the last re-coverage start
                self.station.group.set_enabled(False)
                for i, s in enumerate(states):
                    if s in (State.HOVERING, State.FLYING):
                        fleet.land(i)
                self.phase = "landing"
        elif self.phase == "landing" and not any(s in (State.TAKING_OFF, State.HOVERING, State.FLYING, State.LANDING)
                                                 for s in states):
            self.phase = "done"
            self.finished = True
        if self.phase in ("takeoff", "climb") and any(s in (State.EMERGENCY, State.LOST) for s in states):
            self.phase = "aborted"
            self.finished = True
