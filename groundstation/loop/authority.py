"""Command authority: one owner per drone and a fixed precedence between command sources.

Every command to a drone carries its source. A source may command a drone that nobody
holds, that it holds itself, or that a lower-precedence source holds (it takes the drone);
a lower source is refused while a higher one holds it, with a reason naming the holder.
When a source takes a drone from another, or releases it, the subscribers are told at
once (`on_change(i, old, new)`), in the loop thread: an event, not a poll.

Precedence, highest first:

    estop > failsafe:crash > failsafe:mocap_loss > failsafe:geofence > failsafe:battery
          > failsafe:link > operator > mission > script

- `estop` stops motors; it is always accepted and holds the drone until an operator `reset`.
- a failsafe holds a drone from the moment it reacts until it releases it (hold over,
  landed for good stays held: a drone landed by a failsafe is not given back by itself);
- `operator`: commands from the bus (CLI, console); holds the drone until the operator
  sends `release` (the drone goes back to whoever may take it: the mission's pool);
- `mission`: the group system; `script`: the pattern flight and other scripted flights.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

FAILSAFE_KINDS = ("crash", "mocap_loss", "geofence", "battery", "link")
SOURCES: tuple[str, ...] = ("estop", *(f"failsafe:{k}" for k in FAILSAFE_KINDS), "operator", "mission", "script")
RANK = {s: k for k, s in enumerate(SOURCES)}


def failsafe(kind: str) -> str:
    """The source name of failsafe `kind` (crash, mocap_loss, geofence, battery, link)."""
    src = f"failsafe:{kind}"
    if src not in RANK:
        raise ValueError(f"unknown failsafe kind {kind!r} (known: {', '.join(FAILSAFE_KINDS)})")
    return src


def check_source(source: str) -> str:
    if source not in RANK:
        raise ValueError(f"unknown command source {source!r} (known: {', '.join(SOURCES)})")
    return source


@dataclass(frozen=True)
class Refusal:
    """Why a command was refused: the drone is held by a higher-precedence source."""

    drone: str
    source: str
    holder: str

    def __str__(self) -> str:
        return f"{self.drone} is held by {self.holder}; {self.source} may not command it until {self.holder} releases it"


Listener = Callable[[int, "str | None", "str | None"], None]  # (drone index, old owner, new owner)


class Authority:
    """Owners of `names` (None = nobody) and the subscribers told of every change."""

    def __init__(self, names: list[str]) -> None:
        self.names = list(names)
        self.owner: list[str | None] = [None] * len(self.names)
        self._rank = np.full(len(self.names), len(SOURCES), dtype=np.int8)  # the owner's rank; nobody: last
        self.listeners: list[Listener] = []

    def holder(self, i: int) -> str | None:
        return self.owner[i]

    def may(self, i: int, source: str) -> bool:
        """Would `source` be allowed to command drone i now?"""
        rank = RANK[check_source(source)]
        cur = self.owner[i]
        return cur is None or rank <= RANK[cur]

    def may_all(self, source: str) -> np.ndarray:
        """(n,) bool: which drones `source` may command now (`may` for the whole fleet at once)."""
        return self._rank >= RANK[check_source(source)]

    def refusal(self, i: int, source: str) -> Refusal | None:
        """None if `source` may command drone i, else the reason."""
        if self.may(i, source):
            return None
        return Refusal(self.names[i], source, self.owner[i] or "")

    def take(self, i: int, source: str) -> bool:
        """Make `source` the owner of drone i if it may; True if it holds it now."""
        if not self.may(i, source):
            return False
        old = self.owner[i]
        if old != source:
            self.owner[i] = source
            self._rank[i] = RANK[source]
            self._tell(i, old, source)
        return True

    def release(self, i: int, source: str) -> bool:
        """`source` gives drone i back (nobody holds it then); False if it did not hold it."""
        if self.owner[i] != source:
            return False
        self.owner[i] = None
        self._rank[i] = len(SOURCES)
        self._tell(i, source, None)
        return True

    def clear(self, i: int) -> None:
        """Nobody holds drone i any more (an operator reset after an emergency stop)."""
        old = self.owner[i]
        if old is not None:
            self.owner[i] = None
            self._rank[i] = len(SOURCES)
            self._tell(i, old, None)

    def held_by(self, source: str) -> list[int]:
        return [i for i, o in enumerate(self.owner) if o == source]

    def _tell(self, i: int, old: str | None, new: str | None) -> None:
        for cb in list(self.listeners):
            cb(i, old, new)
