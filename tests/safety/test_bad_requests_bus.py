"""Bad requests over the real bus (loopback, free port, no scouting): refused whole before anything
runs, answered in one line, recorded (request, then reply) like every other command, while the
loop keeps ticking. Issue 16's bus cases, then a hypothesis fuzz of all three queryables."""
from __future__ import annotations

import json
import logging
import os
import threading
import time

import numpy as np
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from groundstation.app.station import Station
from groundstation.bus import messages as msg
from groundstation.core.errors import UserError
from groundstation.loop.statemachine import State
from groundstation.recording.reader import read_messages
from tests.safety.fuzzing import WEIRD, mutated, to_json
from tests.safety.harness import station_config


class Live:
    """A simulated station paced to the wall clock, serving the bus on a loopback port, in a thread;
    `ask(key, raw)` sends raw payload bytes from a second zenoh session and returns the Reply."""

    def __init__(self, tmp_path, port: int) -> None:
        cfg = station_config(n=2, recording=str(tmp_path))
        self.station = Station(cfg, "live", listen=[f"tcp/127.0.0.1:{port}"], record=True, recording_dir=str(tmp_path),
                               realtime=True)
        self.station.start()
        self.fleet = self.station.fleet
        self._stop = threading.Event()
        self.errors: list[BaseException] = []
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("listen/endpoints", "[]")
        conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        self.client = zenoh.open(conf)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:  # the client has joined once a query is answered
            try:
                self.ask("gs/fleet/cmd", b'{"action":"hover"}', timeout=0.5)
                break
            except AssertionError:
                continue

    def _run(self) -> None:
        try:
            self.station.run(lambda f: self._stop.is_set())
        except BaseException as exc:  # the test fails on it
            self.errors.append(exc)

    def ask(self, key: str, raw: bytes, timeout: float = 3.0) -> msg.Reply:
        for reply in self.client.get(key, payload=raw, timeout=timeout):
            assert reply.ok is not None, reply.err.payload.to_string()
            return msg.decode(msg.Reply, reply.ok.payload.to_bytes())
        raise AssertionError(f"no reply from {key} within {timeout} s")

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=10)
        self.client.close()
        self.station.shutdown(land_timeout=5)
        assert not self.errors, self.errors

    def recorded(self) -> list[tuple[str, dict]]:
        """(key, message) of every command and reply in the recording, in file order."""
        assert self.station.recording is not None
        out = []
        for topic, _, payload in read_messages(self.station.recording):
            if topic.endswith(("/cmd", "/cmd/reply", "/events/new", "/events/new/reply")):
                out.append((topic, json.loads(payload)))
        return out


@pytest.fixture
def live(tmp_path, port):
    lv = Live(tmp_path, port)
    try:
        yield lv
    finally:
        lv.close()


def _refused(reply: msg.Reply, *words: str) -> None:
    assert not reply.ok, reply
    assert "\n" not in reply.message and "internal error" not in reply.message and "Traceback" not in reply.message
    for w in words:
        assert w in reply.message, reply.message


def test_a_request_with_an_infinite_number_is_refused_before_it_runs_and_recorded(live):
    raw = b'{"action":"takeoff","args":{"height":0.5,"note":1e999}}'
    reply = live.ask("gs/drone/cf1/cmd", raw)
    _refused(reply, "gs/drone/cf1/cmd", "1e999", "out of range")
    time.sleep(0.2)
    assert live.fleet.states[0] == State.IDLE  # nothing ran: no take-off
    live.station.stop_recording()
    rec = [(k, m) for k, m in live.recorded() if k.startswith("gs/drone/cf1/cmd")]
    assert [k for k, _ in rec] == ["gs/drone/cf1/cmd", "gs/drone/cf1/cmd/reply"]  # asked, then answered
    asked, answered = rec[0][1], rec[1][1]
    assert asked["type"] == "gs.RefusedRequest" and "1e999" in asked["payload"] and asked["size"] == len(raw)
    assert answered["ok"] is False and answered["message"] == reply.message


def test_an_unknown_argument_is_refused_not_ignored(live):
    _refused(live.ask("gs/drone/cf1/cmd", b'{"action":"takeoff","args":{"height":0.5,"note":1}}'), "args.note")
    time.sleep(0.1)
    assert live.fleet.states[0] == State.IDLE


@pytest.mark.parametrize("key", ["gs/drone/cf1/cmd", "gs/fleet/cmd", "gs/events/new"])
def test_json_nested_100000_deep_is_refused_in_one_line_on_every_queryable(live, key):
    _refused(live.ask(key, b"[" * 100_000 + b"]" * 100_000), "larger than the limit")
    _refused(live.ask(key, b"[" * 5000 + b"]" * 5000), "nested more than 16")  # within the size limit
    assert live.ask("gs/fleet/cmd", b'{"action":"hover"}').message  # still answering


def test_a_boolean_argument_must_be_a_boolean(live):
    was = live.station.recording
    _refused(live.ask("gs/fleet/cmd", b'{"action":"recording","args":{"on":"no"}}'), "args.on", "true or false")
    _refused(live.ask("gs/fleet/cmd", b'{"action":"group","args":{"enabled":1}}'), "args.enabled")
    _refused(live.ask("gs/drone/cf1/cmd", b'{"action":"takeoff","args":{"height":true}}'), "args.height")
    assert live.station.recording == was and live.station.outbox.recorder is not None


def test_goto_above_the_geofence_ceiling_is_refused_up_front(live):
    assert live.ask("gs/drone/cf1/cmd", b'{"action":"takeoff"}').ok
    deadline = time.monotonic() + 15
    while live.fleet.states[0] != State.HOVERING and time.monotonic() < deadline:
        time.sleep(0.05)
    assert live.fleet.states[0] == State.HOVERING
    reply = live.ask("gs/drone/cf1/cmd", b'{"action":"goto","position":[1.0,1.0,2.95]}')  # fence top: 3 - 0.2 m
    _refused(reply, "leaves the geofence")
    assert live.fleet.states[0] == State.HOVERING and live.fleet.targets[0, 2] < 1.0  # never flown


def test_events_outside_their_bounds_are_refused_and_use_up_no_id(tmp_path):
    # in lockstep (the group system decides inline): what the queryable does, decode then add_event
    st_ = Station(station_config(n=2), "events", bus=False, record=False)
    try:
        st_.start()
        st_.enable_group_system(True, progress=False)

        def ask(raw: bytes) -> msg.Reply:
            try:
                req = msg.decode(msg.EventRequest, raw, "gs/events/new", max_bytes=msg.MAX_REQUEST_BYTES)
                return st_.add_event(req)
            except UserError as exc:
                return msg.Reply(False, str(exc))

        _refused(ask(b'{"position":[1.0,2.0],"m":1,"service":1e308}'), "service", "3600")
        _refused(ask(b'{"position":[1.0,2.0],"m":1,"service":4000}'), "service", "3600")
        _refused(ask(b'{"position":[1.0,2.0],"m":true}'), "m")
        _refused(ask(b'{"position":[9.0,2.0],"m":1}'), "outside the arena", "(9, 2)")
        _refused(ask(b'{"position":[1.0,2.0],"m":5}'), "m = 5")
        ok = ask(b'{"position":[1.0,2.0],"m":1,"service":2.0}')
        assert ok.ok and ok.data["id"] == "e1", ok  # the refused ones took no id
        assert ask(b'{"position":[1.5,2.0],"m":1,"service":2.0}').data["id"] == "e2"
    finally:
        st_.shutdown()


def test_event_errors_print_plain_numbers():
    from groundstation.core.arena import Arena
    from groundstation.dispatch.events import Event, EventError, validate_event

    arena = Arena(size=[4.0, 4.0], resolution=0.1)
    with pytest.raises(EventError) as err:
        validate_event(Event(id="e1", position=(np.float64(5.0), np.float64(2.0))), arena, 2)
    assert "(5, 2)" in str(err.value) and "np." not in str(err.value)
    with pytest.raises(EventError) as err:
        validate_event(Event(id="e1", position=(1.0, 1.0), service_time=np.float64(np.inf)), arena, 2)
    assert "np." not in str(err.value)


def test_gains_beyond_their_stability_bound_are_refused_naming_the_gain(live):
    _refused(live.ask("gs/drone/cf1/cmd", b'{"action":"gains","gains":{"vel_kp_xy":1e308}}'), "vel_kp_xy", "stability")
    _refused(live.ask("gs/drone/cf1/cmd", b'{"action":"gains","gains":{"pos_kp_xy":-1}}'), "pos_kp_xy")
    ok = live.ask("gs/drone/cf1/cmd", b'{"action":"gains","gains":{"vel_kp_xy":7.5}}')
    assert ok.ok and ok.data["gains"]["vel_kp_xy"] == 7.5


def test_fault_arguments_beyond_their_bounds_are_refused(live):
    base = {"drone": "cf1", "kind": "gust"}
    for extra, word in [({"delay": 1e307}, "delay"), ({"duration": 1e308}, "duration"),
                        ({"direction": [1e-320, 0, 0]}, "direction"), ({"magnitude": 1e9}, "magnitude")]:
        _refused(live.ask("gs/fleet/cmd", json.dumps({"action": "fault", "args": {**base, **extra}}).encode()), word)
    assert not live.station.backend.world.faults.faults


# ---- the fuzz: every queryable, generated payloads -------------------------------------------
TEMPLATES = [
    ("gs/drone/cf1/cmd", {"action": "takeoff", "args": {"height": 0.5}}),
    ("gs/drone/cf2/cmd", {"action": "goto", "position": [1.0, 2.0, 0.6], "yaw": 0.3}),
    ("gs/drone/cf1/cmd", {"action": "gains", "gains": {"pos_kp_xy": 2.0}}),
    ("gs/drone/cf2/cmd", {"action": "land"}),
    ("gs/fleet/cmd", {"action": "fault", "args": {"drone": "cf2", "kind": "gust", "duration": 0.2, "magnitude": 1.0,
                                                  "direction": [0.0, 1.0, 0.0]}}),
    ("gs/fleet/cmd", {"action": "group", "args": {"enabled": False}}),
    ("gs/fleet/cmd", {"action": "hover"}),
    ("gs/events/new", {"position": [1.0, 2.0], "m": 1, "service": 1.0}),
]
PAYLOADS = st.one_of(
    st.tuples(st.sampled_from(TEMPLATES), st.data()).map(lambda t: (t[0][0], to_json(t[1].draw(mutated(t[0][1]))).encode())),
    st.tuples(st.sampled_from([k for k, _ in TEMPLATES]), st.binary(max_size=64)),
    st.tuples(st.sampled_from([k for k, _ in TEMPLATES]), WEIRD.map(lambda v: to_json(v).encode())),
    st.tuples(st.sampled_from([k for k, _ in TEMPLATES]), st.integers(17, 3000).map(lambda d: b"{\"a\":" * d + b"1" + b"}" * d)),
)


@pytest.fixture
def live_group(live):
    """`live` with the group system built (paused) up front: building it is the one command that holds
    the loop for seconds (coverage table, decision process), done once here, not in the fuzz."""
    reply = live.ask("gs/fleet/cmd", b'{"action":"group","args":{"enabled":false}}', timeout=60)
    assert reply.ok, reply
    return live


@settings(max_examples=int(os.environ.get("GS_FUZZ_EXAMPLES", 80)), deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(items=st.lists(PAYLOADS, min_size=1, max_size=3))
def test_fuzz_every_queryable_refuses_clearly_or_acts_and_the_loop_keeps_ticking(live_group, caplog, items):
    live = live_group
    caplog.set_level(logging.ERROR)
    ticks0, t0 = live.fleet.tick_count, time.monotonic()
    for key, raw in items:
        reply = live.ask(key, raw)
        assert reply.message and "\n" not in reply.message and "internal error" not in reply.message, reply
        assert "np.float64" not in reply.message and "Traceback" not in reply.message
    assert not [r for r in caplog.records if r.exc_info], "a bad request logged a traceback"
    assert np.all(np.isfinite(live.station.backend.world.positions))
    elapsed = time.monotonic() - t0
    if elapsed > 0.5:  # the loop ticked on meanwhile (100 Hz; generous for a loaded machine)
        assert live.fleet.tick_count - ticks0 >= 0.2 * elapsed * 100
    assert live.thread.is_alive() and not live.errors


def test_every_command_is_recorded_request_then_reply(live):
    sent = [("gs/drone/cf1/cmd", b'{"action":"hover"}'), ("gs/fleet/cmd", b"not json"),
            ("gs/events/new", b'{"position":[1,2],"m":1}'), ("gs/drone/cf2/cmd", b'{"action":"takeoff","args":{"height":1e999}}')]
    for key, raw in sent:
        live.ask(key, raw)
    live.station.stop_recording()
    rec = [(k, m) for k, m in live.recorded()]
    keys = [k for k, _ in rec]
    for key, _ in sent:
        i = keys.index(key)  # the first on this key is the request, then its reply
        assert keys[i + 1] == f"{key}/reply", keys
    last = [m for k, m in rec if k == "gs/fleet/cmd"][-1]
    assert last["type"] == "gs.RefusedRequest" and last["payload"] == "not json"  # as received


def test_a_takeoff_above_the_geofence_ceiling_is_refused_up_front():
    from tests.safety.harness import Rig

    r = Rig(station_config(n=1))
    try:
        r.run_for(0.2)
        with pytest.raises(UserError, match=r"cf1: takeoff to 2.85 m refused: 2.85 m is above the geofence ceiling \(2.8 m\)"):
            r.station.drone_command("cf1", msg.Command(action="takeoff", args={"height": 2.85}))
        assert r.fleet.states[0] == State.IDLE  # never left the floor
        assert r.station.drone_command("cf1", msg.Command(action="takeoff", args={"height": 2.75})).ok
    finally:
        r.close()
