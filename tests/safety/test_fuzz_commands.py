"""Bus command handlers under generated input: `Station.drone_command` / `fleet_command` only
ever refuse with UserError or TransitionError, and a refused command changes nothing."""
from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from groundstation.app.station import Station
from groundstation.bus import messages as msg
from groundstation.core.errors import UserError
from groundstation.loop.statemachine import State, TransitionError
from tests.safety.fuzzing import mutated, to_json
from tests.safety.harness import station_config

TEMPLATES = [
    {"action": "takeoff", "args": {"height": 0.5}},
    {"action": "land"}, {"action": "hover"}, {"action": "estop"}, {"action": "reset"},
    {"action": "goto", "position": [1.0, 2.0, 0.6], "yaw": 0.3},
    {"action": "gains", "gains": {"pos_kp_xy": 2.0, "vel_kp_z": 5.0}},
    {"action": "fault", "args": {"drone": "cf1", "kind": "gust", "duration": 0.5, "magnitude": 1.0}},
    {"action": "recording", "args": {"on": False}},
]
NAMES = st.one_of(st.sampled_from(["cf1", "cf2", "cf3"]), st.text(max_size=6))
def fast(n: int) -> settings:
    return settings(max_examples=n, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def station(tmp_path_factory):
    cfg = station_config(n=3, recording=str(tmp_path_factory.mktemp("rec")))
    s = Station(cfg, "fuzz", bus=False, record=False)
    s.start()
    s.run(lambda fl: fl.tick_count >= 3)
    s.fleet.takeoff(0)
    s.fleet.takeoff(1)
    s.run(lambda fl: fl.states[0] == State.HOVERING and fl.states[1] == State.HOVERING, max_time=15)
    yield s
    s.shutdown(land_timeout=5)


def _snapshot(s: Station):
    f = s.fleet
    return (list(f.states), f.targets.copy(), f.controller.kind.copy(), len(s.backend.world.faults.faults))


def _same(a, b) -> bool:
    return a[0] == b[0] and np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2]) and a[3] == b[3]


def _command(data: dict) -> msg.Command | None:
    """The command the station's edge lets through (bounds, types, arguments), None if refused there."""
    try:
        return msg.decode(msg.Command, to_json(data), "gs/drone/x/cmd", max_bytes=msg.MAX_REQUEST_BYTES)
    except UserError:
        return None


def test_takeoff_with_a_non_numeric_height_is_a_user_error(station):
    with pytest.raises(UserError):
        station.drone_command("cf3", msg.Command(action="takeoff", args={"height": "high"}))


def _apply(station: Station, call) -> None:
    before = _snapshot(station)
    try:
        reply = call()
    except (UserError, TransitionError) as exc:
        assert str(exc).strip()
        assert _same(before, _snapshot(station)), f"refused command changed the station: {exc}"
        return
    assert isinstance(reply, msg.Reply)


@fast(400)
@given(template=st.sampled_from(TEMPLATES), data=st.data(), name=NAMES)
def test_drone_commands(station, template, data, name):
    cmd = _command(data.draw(mutated(template, max_mutations=2)))
    if cmd is not None and cmd.action != "recording":
        _apply(station, lambda: station.drone_command(name, cmd))


@fast(200)
@given(template=st.sampled_from(TEMPLATES), data=st.data())
def test_fleet_commands(station, template, data):
    cmd = _command(data.draw(mutated(template, max_mutations=2)))
    if cmd is not None and not (cmd.action == "recording" and cmd.args.get("on", True)):
        _apply(station, lambda: station.fleet_command(cmd))


def test_loop_still_runs_after_the_fuzz(station):
    t0 = station.clock.now()
    station.run(lambda fl: fl.clock.now() >= t0 + 0.2)
    assert station.clock.now() >= t0 + 0.2
    assert json.loads(msg.encode(msg.Reply(True, "ok")))["ok"] is True
