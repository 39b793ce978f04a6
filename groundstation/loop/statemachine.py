"""Per-drone flight state machine: which commands are legal in which state.

    disconnected --connected--> idle --takeoff--> taking_off --airborne--> hovering
    hovering --goto--> flying --arrived--> hovering;  flying --goto--> flying (re-route)
    taking_off | hovering | flying --land--> landing --landed--> idle
    any connected state --estop--> emergency --reset (motors off)--> idle
    any connected state --link_lost--> lost --reconnected--> idle (never resumes old commands)
    idle --disconnect--> disconnected
Illegal transitions raise `TransitionError` with the reason; the state is unchanged.
"""
from __future__ import annotations

from enum import Enum
from typing import Iterable, Iterator

import numpy as np


class State(str, Enum):
    DISCONNECTED = "disconnected"
    IDLE = "idle"
    TAKING_OFF = "taking_off"
    HOVERING = "hovering"
    FLYING = "flying"
    LANDING = "landing"
    EMERGENCY = "emergency"
    LOST = "lost"


AIRBORNE = frozenset({State.TAKING_OFF, State.HOVERING, State.FLYING, State.LANDING})
STEADY = frozenset({State.HOVERING, State.FLYING})  # airborne and free to take a path
CONNECTED = frozenset(set(State) - {State.DISCONNECTED, State.LOST})

_S = State
TRANSITIONS: dict[tuple[State, str], State] = {
    (_S.DISCONNECTED, "connected"): _S.IDLE,
    (_S.IDLE, "takeoff"): _S.TAKING_OFF,
    (_S.IDLE, "disconnect"): _S.DISCONNECTED,
    (_S.TAKING_OFF, "airborne"): _S.HOVERING,
    (_S.HOVERING, "goto"): _S.FLYING,
    (_S.FLYING, "goto"): _S.FLYING,
    (_S.FLYING, "arrived"): _S.HOVERING,
    (_S.HOVERING, "hover"): _S.HOVERING,
    (_S.FLYING, "hover"): _S.HOVERING,
    (_S.TAKING_OFF, "land"): _S.LANDING,
    (_S.HOVERING, "land"): _S.LANDING,
    (_S.FLYING, "land"): _S.LANDING,
    (_S.LANDING, "land"): _S.LANDING,  # the landing planned again from where the drone is
    (_S.LANDING, "hover"): _S.HOVERING,  # a go-around: the landing given up, holding where it is
    (_S.LANDING, "landed"): _S.IDLE,
    (_S.EMERGENCY, "reset"): _S.IDLE,
    (_S.LOST, "reconnected"): _S.IDLE,
}
for _s in CONNECTED:
    TRANSITIONS[(_s, "estop")] = _S.EMERGENCY
    TRANSITIONS[(_s, "link_lost")] = _S.LOST
EVENTS = frozenset(e for _, e in TRANSITIONS)


class TransitionError(ValueError):
    """An event that is not allowed in the current state."""


def next_state(state: State, event: str) -> State:
    """The state after `event`, or TransitionError naming why not."""
    if event not in EVENTS:
        raise TransitionError(f"unknown command {event!r} (known: {', '.join(sorted(EVENTS))})")
    new = TRANSITIONS.get((state, event))
    if new is None:
        allowed = sorted(e for (s, e) in TRANSITIONS if s == state)
        raise TransitionError(f"cannot {event} while {state.value} (allowed: {', '.join(allowed) or 'nothing'})")
    return new


CODES = {s: k for k, s in enumerate(State)}
_BY_CODE = list(State)


class FleetStates:
    """Every drone's State, and the same as an array of codes (`codes`) that the loop and the
    failsafes test with one numpy operation: `mask(AIRBORNE)` is which drones are airborne.
    `states[i]` reads and writes like a list of State."""

    def __init__(self, states: Iterable[State]) -> None:
        self._list = list(states)
        self.codes = np.array([CODES[s] for s in self._list], dtype=np.int8)
        self._luts: dict[State | frozenset[State], np.ndarray] = {}
        self._counts = [0] * len(_BY_CODE)  # drones per State code, kept by __setitem__
        for s in self._list:
            self._counts[CODES[s]] += 1
        self._code_sets: dict[State | frozenset[State], tuple[int, ...]] = {}

    def __getitem__(self, i: int) -> State:
        return self._list[i]

    def __setitem__(self, i: int, state: State) -> None:
        code = CODES[state]
        self._counts[CODES[self._list[i]]] -= 1
        self._counts[code] += 1
        self._list[i] = state
        self.codes[i] = code

    def __len__(self) -> int:
        return len(self._list)

    def __iter__(self) -> Iterator[State]:
        return iter(self._list)

    def __eq__(self, other: object) -> bool:
        return list(self) == list(other) if isinstance(other, (list, FleetStates)) else NotImplemented

    def __repr__(self) -> str:
        return f"FleetStates({[s.value for s in self._list]})"

    def mask(self, states: "frozenset[State] | State") -> np.ndarray:
        """(n,) bool: which drones are in one of `states`."""
        lut = self._luts.get(states)
        if lut is None:
            key = frozenset((states,)) if isinstance(states, State) else frozenset(states)
            lut = self._luts[states] = np.array([s in key for s in _BY_CODE])
        return lut[self.codes]

    def count(self, states: "frozenset[State] | State") -> int:
        """How many drones are in one of `states` (plain integers: no array operation)."""
        codes = self._code_sets.get(states)
        if codes is None:
            key = frozenset((states,)) if isinstance(states, State) else frozenset(states)
            codes = self._code_sets[states] = tuple(sorted(CODES[s] for s in key))
        counts = self._counts
        return sum([counts[c] for c in codes])

    def values(self) -> list[str]:
        return [s.value for s in self._list]
