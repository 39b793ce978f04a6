"""The full mission (report Fig. 17): take off, spread to the optimal coverage, serve the
event stream with the group system, land when every event is done or failed."""
from __future__ import annotations

import logging

import numpy as np

from groundstation.core.errors import UserError
from groundstation.loop.fleet import Fleet
from groundstation.loop.statemachine import AIRBORNE, State, TransitionError

log = logging.getLogger(__name__)


MISSION = "mission"  # the script flies the mission's drones as the mission source (loop/authority.py)


class MissionScript:
    """Fleet listener driving the mission phases: takeoff -> serve -> landing -> done.

    A drone a failsafe or the operator holds is not the mission's: the script does not wait
    for it to climb, and lands only the drones it may command; the mission ends when every
    event is served or failed and every drone is down."""

    def __init__(self, station, settle: float = 2.0) -> None:
        self.station = station
        self.phase = "takeoff"
        self.finished = False
        self.settle = settle
        self._t_done: float | None = None
        self.tracks: list[np.ndarray] = []  # ground-truth positions, one (n, 3) row set per 10 ticks

    @staticmethod
    def _mission_may(fleet: Fleet, i: int) -> bool:
        return fleet.authority.may(i, MISSION)

    def __call__(self, fleet: Fleet) -> None:
        states = fleet.states
        t = fleet.clock.now()
        world = self.station.backend.world
        if world is not None and fleet.tick_count % 10 == 0:
            self.tracks.append(np.array(world.positions))
        if self.phase == "takeoff":
            for i, s in enumerate(states):
                if s == State.IDLE and self._mission_may(fleet, i):
                    try:
                        fleet.takeoff(i, source=MISSION)
                    except (UserError, TransitionError) as exc:
                        fleet.alert(i, "mission", f"not taking off: {exc}")
            self.phase = "climb"
        elif self.phase == "climb":
            climbing = [i for i, s in enumerate(states) if s == State.TAKING_OFF and self._mission_may(fleet, i)]
            flying = [i for i, s in enumerate(states) if s in (State.HOVERING, State.FLYING)]
            if not climbing and flying:
                self.station.enable_group_system(True)
                self.phase = "serve"
                log.info("fleet airborne: group system enabled")
            elif not climbing and not any(s in AIRBORNE for s in states):
                self.phase = "aborted"
                self.finished = True
        elif self.phase == "serve" and self.station.group is not None and self.station.group.finished:
            if self._t_done is None:
                self._t_done = t
            if t - self._t_done >= self.settle:  # let the last re-coverage start
                self.station.group.set_enabled(False)
                self.phase = "landing"
        if self.phase == "landing":
            for i, s in enumerate(states):
                if s in (State.HOVERING, State.FLYING) and self._mission_may(fleet, i):
                    fleet.land(i, source=MISSION)
            if not any(s in AIRBORNE for s in fleet.states):
                self.station.group.release_all()
                self.phase = "done"
                self.finished = True
