"""What the failsafes of one fleet share: who controls each drone, and availability callbacks.

A failsafe that takes a drone over *claims* it; a claim by a higher-priority failsafe
(crash > mocap_loss > geofence > battery > link) replaces a lower one, a lower one cannot take the
drone from a higher one. A drone taken away from its work is *unavailable* (with one or more
reasons); the group system subscribes to `on_drone_unavailable(name, reason)` to reassign
its event, and to `on_drone_available(name)` to use it again.
"""
from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Callable

log = logging.getLogger(__name__)

PRIORITY = {"crash": 0, "mocap_loss": 1, "geofence": 2, "battery": 3, "link": 4}


@dataclass(frozen=True)
class Firing:
    """One failsafe action: station time (s), drone, alert kind, text."""

    t: float
    drone: str
    kind: str
    text: str


class SafetyHooks:
    """Claims, availability and the log of every failsafe action for drones `names`."""

    def __init__(self, names: list[str]) -> None:
        self.names = list(names)
        self.owner: list[str | None] = [None] * len(self.names)
        self.reasons: list[set[str]] = [set() for _ in self.names]
        self.on_drone_unavailable: list[Callable[[str, str], None]] = []
        self.on_drone_available: list[Callable[[str], None]] = []
        self.fired: list[Firing] = []

    def telemetry(self, fleet) -> list:
        """Every driver's telemetry of this tick (the fleet reads it once, before the failsafes)."""
        return fleet.telemetry

    # ---- claims ---------------------------------------------------------------------------
    def claim(self, i: int, kind: str) -> bool:
        """Give drone i to failsafe `kind` unless a higher-priority failsafe holds it."""
        cur = self.owner[i]
        if cur is not None and cur != kind and PRIORITY[cur] <= PRIORITY[kind]:
            return False
        self.owner[i] = kind
        return True

    def owns(self, i: int, kind: str) -> bool:
        return self.owner[i] == kind

    def release(self, i: int, kind: str) -> None:
        if self.owner[i] == kind:
            self.owner[i] = None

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

    def __init__(self, fleet, hooks: SafetyHooks) -> None:
        self.fleet = fleet
        self.hooks = hooks
        self.n = len(fleet.names)
        self._errors = 0

    def fire(self, i: int, kind: str, text: str, severity: str = "critical") -> None:
        """Publish an Alert on `<prefix>/alerts` and log the action."""
        self.fleet.alert(i, kind, text, severity)
        self.hooks.fired.append(Firing(self.fleet.clock.now(), self.fleet.names[i], kind, text))

    def __call__(self, fleet) -> None:
        """Never let a failsafe bug stop the fleet loop: log it, alert, and carry on."""
        try:
            self.step(fleet)
        except Exception as exc:
            log.exception("%s failsafe failed", self.kind)
            self._errors += 1
            if self._errors <= 3:
                self.fleet.alert(None, "failsafe_error", f"{self.kind} failsafe error: {exc}", "critical")

    @staticmethod
    def land(fleet, i: int) -> bool:
        """Land drone i if it may (taking off, hovering or flying); True if it lands now."""
        from groundstation.loop.statemachine import State

        if fleet.states[i] in (State.TAKING_OFF, State.HOVERING, State.FLYING):
            fleet.land(i)
            return True
        return fleet.states[i] == State.LANDING

    @staticmethod
    def hover(fleet, i: int) -> bool:
        from groundstation.loop.statemachine import State

        if fleet.states[i] in (State.HOVERING, State.FLYING):
            fleet.hover(i)
            return True
        return False

    @abstractmethod
    def step(self, fleet) -> None:
        """One tick: detect, react, publish."""
