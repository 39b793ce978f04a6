"""The flight state machine refuses every illegal transition and allows the legal ones."""
from __future__ import annotations

import pytest

from groundstation.loop.statemachine import EVENTS, TRANSITIONS, State, TransitionError, next_state


@pytest.mark.parametrize("state", list(State))
@pytest.mark.parametrize("event", sorted(EVENTS))
def test_every_pair(state, event):
    if (state, event) in TRANSITIONS:
        assert next_state(state, event) == TRANSITIONS[(state, event)]
    else:
        with pytest.raises(TransitionError) as exc:
            next_state(state, event)
        assert f"cannot {event} while {state.value}" in str(exc.value)


def test_unknown_event():
    with pytest.raises(TransitionError, match="unknown command"):
        next_state(State.IDLE, "fly_to_moon")


def test_key_paths():
    s = State.DISCONNECTED
    for ev in ["connected", "takeoff", "airborne", "goto", "arrived", "land", "landed"]:
        s = next_state(s, ev)
    assert s == State.IDLE
    assert next_state(State.FLYING, "estop") == State.EMERGENCY
    assert next_state(State.LOST, "reconnected") == State.IDLE
    # a lost drone cannot be commanded, and an idle drone cannot land
    for ev in ["takeoff", "goto", "land"]:
        with pytest.raises(TransitionError):
            next_state(State.LOST, ev)
    with pytest.raises(TransitionError):
        next_state(State.IDLE, "land")


def test_a_landing_can_be_planned_again_or_given_up():
    # mocap back during a blind landing: planned again from where the drone is, or a go-around
    assert next_state(State.LANDING, "land") == State.LANDING
    assert next_state(State.LANDING, "hover") == State.HOVERING
    with pytest.raises(TransitionError):
        next_state(State.LANDING, "goto")  # a go-around holds first; only then may it fly elsewhere
