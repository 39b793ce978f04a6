"""Event validation: clear one-line errors for bad input."""
import math

import numpy as np
import pytest

from groundstation.core.arena import Arena, Box
from groundstation.core.errors import UserError
from groundstation.dispatch import Event, EventError, EventState, validate_event

ARENA = Arena([10.0, 8.0], 0.1, [Box([3.0, 2.0], [4.0, 6.0])])


def test_valid_event_is_cleaned_up():
    ev = validate_event(Event("e1", [1, 2], m=np.int64(2), service_time=3, arrival_time=1), ARENA, 4)
    assert ev.position == (1.0, 2.0) and type(ev.m) is int and ev.service_time == 3.0
    assert ev.status is EventState.QUEUED and ev.waiting_time is None
    d = ev.to_dict()
    assert d["status"] == "queued" and d["position"] == [1.0, 2.0]
    # a 2-D arena accepts a height as well
    assert validate_event(Event("e2", (1.0, 2.0, 0.7)), ARENA, 4).position == (1.0, 2.0, 0.7)


@pytest.mark.parametrize("event,words", [
    (Event("a", (11.0, 2.0)), ["event a", "outside the arena"]),
    (Event("a", (-0.1, 2.0)), ["outside the arena"]),
    (Event("a", (3.5, 4.0)), ["inside an obstacle"]),
    (Event("a", (3.0, 2.0)), ["inside an obstacle"]),           # on the boundary counts
    (Event("a", (1.0, 1.0), m=0), ["m = 0", "out of range", "1..4"]),
    (Event("a", (1.0, 1.0), m=5), ["m = 5", "out of range"]),
    (Event("a", (1.0, 1.0), m=1.5), ["m: expected an integer"]),
    (Event("a", (1.0, 1.0), m=True), ["m: expected an integer"]),
    (Event("a", (math.nan, 1.0)), ["position[0]", "finite"]),
    (Event("a", (1.0, 1.0), service_time=-1.0), ["service_time", "0..3600"]),
    (Event("a", (1.0, 1.0), service_time=1e308), ["service_time", "0..3600"]),
    (Event("a", (1.0, 1.0), service_time=math.inf), ["service_time", "finite"]),
    (Event("a", (1.0, 1.0), arrival_time=math.nan), ["arrival_time", "finite"]),
    (Event("a", (1.0,)), ["expected 2 or 3 coordinates"]),
    (Event("a", (1.0, "x")), ["position[1]", "expected a number"]),
    (Event("", (1.0, 1.0)), ["id", "non-empty"]),
])
def test_bad_events_raise_one_line_errors(event, words):
    with pytest.raises(EventError) as info:
        validate_event(event, ARENA, 4)
    assert isinstance(info.value, UserError)
    msg = str(info.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg
