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
