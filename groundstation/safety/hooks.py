"""What the failsafes of one fleet share: who controls each drone, and availability callbacks.

A failsafe that takes a drone over *claims* it: it becomes the drone's owner in the fleet's
command authority (loop/authority.py: estop > crash > mocap_loss > geofence > battery >
link > operator > mission > script), so a higher-priority failsafe replaces a lower one, a
lower one cannot take the drone from a higher one, and the operator and the group system
are refused (and told, through the authority's listeners) while a failsafe holds it. A
drone taken away from its work is also *unavailable* (with one or more reasons), reported
through `on_drone_unavailable(name, reason)` / `on_drone_available(name)`.
"""
from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Iterable

import numpy as np

from drivers.base import TelemetryTable
from groundstation.loop.authority import FAILSAFE_KINDS, Authority, failsafe
from groundstation.loop.statemachine import CODES, State

if TYPE_CHECKING:  # the failsafes act on the loop; the loop never imports them
    from groundstation.loop.fleet import Fleet

log = logging.getLogger(__name__)

PRIORITY = {kind: k for k, kind in enumerate(FAILSAFE_KINDS)}  # crash first


def state_table(states: Iterable[State]) -> np.ndarray:
    """(len(State),) bool by state code (`FleetStates.codes`): True for `states`; for the kernels."""
    table = np.zeros(len(CODES), dtype=np.bool_)
    for s in states:
        table[CODES[s]] = True
    return table


@dataclass(frozen=True)
class Firing:
    """One failsafe action: station time (s), drone, alert kind, text."""

    t: float
    drone: str
    kind: str
    text: str


class SafetyHooks:
    """Claims, availability and the log of every failsafe action for drones `names`."""

    def __init__(self, names: list[str], authority: Authority | None = None) -> None:
        self.names = list(names)
        self.authority = authority if authority is not None else Authority(self.names)
        self.reasons: list[set[str]] = [set() for _ in self.names]
        self.on_drone_unavailable: list[Callable[[str, str], None]] = []
        self.on_drone_available: list[Callable[[str], None]] = []
        self.fired: list[Firing] = []

    def telemetry(self, fleet: Fleet) -> TelemetryTable:
        """Every driver's telemetry of this tick (the fleet reads it once, before the failsafes)."""
        return fleet.telemetry

    # ---- claims ---------------------------------------------------------------------------
    @property
    def owner(self) -> list[str | None]:
        """The failsafe kind holding each drone (None: no failsafe holds it)."""
        return [o.split(":", 1)[1] if o and o.startswith("failsafe:") else None for o in self.authority.owner]

    def claim(self, i: int, kind: str) -> bool:
        """Give drone i to failsafe `kind` unless an emergency stop or a higher-priority failsafe holds it."""
        return self.authority.take(i, failsafe(kind))

    def owns(self, i: int, kind: str) -> bool:
        return self.authority.holder(i) == failsafe(kind)

    def release(self, i: int, kind: str) -> None:
        self.authority.release(i, failsafe(kind))

    # ---- availability ---------------------------------------------------------------------
    def is_available(self, name: str) -> bool:
        return not self.reasons[self.names.index(name)]

    @property
    def unavailable(self) -> dict[str, list[str]]:
        return {n: sorted(r) for n, r in zip(self.names, self.reasons) if r}

    def mark_unavailable(self, i: int, reason: str) -> None:
        """Add `reason`; the callbacks run when the drone was available until now."""
        was = bool(self.reasons[i])
        self.reasons[i].add(reason)
        if not was:
            for cb in list(self.on_drone_unavailable):
                try:
                    cb(self.names[i], reason)
                except Exception:  # a subscriber bug must not stop the failsafes
                    log.exception("on_drone_unavailable callback failed")

    def mark_available(self, i: int, reason: str) -> None:
        """Drop `reason`; the callbacks run when no reason is left."""
        if reason not in self.reasons[i]:
            return
        self.reasons[i].discard(reason)
        if not self.reasons[i]:
            for cb in list(self.on_drone_available):
                try:
                    cb(self.names[i])
                except Exception:
                    log.exception("on_drone_available callback failed")


class Failsafe(ABC):
    """Base of every failsafe: a fleet listener (called each tick in the loop thread)."""

    kind = ""

    def __init__(self, fleet: Fleet, hooks: SafetyHooks) -> None:
        self.fleet = fleet
        self.hooks = hooks
        self.source = failsafe(self.kind)  # the command source of this failsafe's commands
        self.n = len(fleet.names)
        self._errors = 0

    def fire(self, i: int, kind: str, text: str, severity: str = "critical") -> None:
        """Publish an Alert on `<prefix>/alerts` and log the action."""
        self.fleet.alert(i, kind, text, severity)
        self.hooks.fired.append(Firing(self.fleet.clock.now(), self.fleet.names[i], kind, text))

    def __call__(self, fleet: Fleet) -> None:
        """Never let a failsafe bug stop the fleet loop: log it, alert, and carry on."""
        try:
            self.step(fleet)
        except Exception as exc:
            log.exception("%s failsafe failed", self.kind)
            self._errors += 1
            if self._errors <= 3:
                self.fleet.alert(None, "failsafe_error", f"{self.kind} failsafe error: {exc}", "critical")

    def land(self, fleet: Fleet, i: int) -> bool:
        """Land drone i if it may (taking off, hovering or flying); True if it lands now."""
        from groundstation.loop.statemachine import State

        if fleet.states[i] in (State.TAKING_OFF, State.HOVERING, State.FLYING):
            fleet.land(i, source=self.source)
            return True
        return fleet.states[i] == State.LANDING

    def hover(self, fleet: Fleet, i: int) -> bool:
        from groundstation.loop.statemachine import State

        if fleet.states[i] in (State.HOVERING, State.FLYING):
            fleet.hover(i, source=self.source)
            return True
        return False

    @abstractmethod
    def step(self, fleet: Fleet) -> None:
        """One tick: detect, react, publish."""
