"""The tick encoder against the one it replaced (one orjson dict per message, kept here as the
reference): the same bytes for every message, fleet and per drone, in hovering, noisy and broken
(NaN, inf, huge, awkward names and strings) fleets; and the telemetry publisher's keys and payloads
against the reference publisher's."""
from __future__ import annotations

import numpy as np
import orjson
import pytest

from groundstation.bus import messages as msg
from groundstation.bus.tick_encoder import SETPOINT_KINDS, TickEncoder
from groundstation.loop.statemachine import CODES
from groundstation.loop.telemetry import STATE_VALUES, TelemetryPublisher, TickSnapshot

pytestmark = pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")  # np.round of 1.8e308, as ever


def ref_clean(a, decimals: int = 4, big: float = 1e6) -> list:
    x = np.clip(np.asarray(a, dtype=float), -big, big)
    x[np.isnan(x)] = 0.0
    return np.round(x, decimals).tolist()


class ReferenceEncoder:
    """groundstation/bus/tick_encoder.py as it was (one dict and one orjson call per message)."""

    def __init__(self, names, uris, bodies):
        self.names, self.uris, self.bodies = list(names), list(uris), list(bodies)
        self._pose, self._state, self._sp, self._fleet = (msg.type_name(c) for c in (
            msg.DronePose, msg.DroneState, msg.Setpoint, msg.FleetTelemetry))
        self._v = msg.SCHEMA_VERSION

    def poses(self, t, position, velocity, yaw, quaternion, pose_age):
        rows = ref_clean(np.column_stack([position, velocity, yaw, quaternion, pose_age]), 5)
        tp, v, dumps = self._pose, self._v, orjson.dumps
        return [dumps({"type": tp, "v": v, "t": t, "name": n, "position": r[0:3], "velocity": r[3:6], "yaw": r[6],
                       "quaternion": r[7:11], "pose_age": r[11]}) for n, r in zip(self.names, rows)]

    def states(self, t, states, onboard, battery_v, link_quality, connected, target, cross_track_error, tasks):
        num = ref_clean(np.column_stack([np.round(np.nan_to_num(np.asarray(battery_v, dtype=float)), 3),
                                         np.round(np.nan_to_num(np.asarray(link_quality, dtype=float)), 3),
                                         target, cross_track_error]), 5)
        tp, v, dumps = self._state, self._v, orjson.dumps
        return [dumps({"type": tp, "v": v, "t": t, "name": n, "state": s, "onboard_state": o, "battery_v": r[0],
                       "link_quality": r[1], "connected": bool(c), "target": r[2:5], "cross_track_error": r[5],
                       "uri": u, "mocap_body": b, "task": task})
                for n, u, b, s, o, c, r, task in zip(self.names, self.uris, self.bodies, states, onboard, connected,
                                                     num, tasks)]

    def setpoints(self, t, kinds, attitude, velocity, position):
        rows = ref_clean(np.column_stack([attitude, velocity, position]), 5)
        tp, v, dumps, ks = self._sp, self._v, orjson.dumps, SETPOINT_KINDS
        return [dumps({"type": tp, "v": v, "t": t, "name": n, "kind": ks[k], "roll": r[0], "pitch": r[1],
                       "yaw_rate": r[2], "thrust": r[3], "velocity": r[4:7], "position": r[7:10]})
                for n, k, r in zip(self.names, kinds.tolist(), rows)]

    def fleet(self, t, valid, position, velocity, yaw, quaternion, pose_age, states, onboard, battery_v, link_quality,
              connected, target, cross_track_error, tasks, kinds, attitude, velocity_setpoint):
        rows = ref_clean(np.column_stack([position, velocity, yaw, quaternion, pose_age,
                                          np.round(np.nan_to_num(np.asarray(battery_v, dtype=float)), 3),
                                          np.round(np.nan_to_num(np.asarray(link_quality, dtype=float)), 3),
                                          target, cross_track_error, attitude, velocity_setpoint]), 5)
        ks = SETPOINT_KINDS
        return orjson.dumps({
            "type": self._fleet, "v": self._v, "t": t, "names": self.names, "valid": [bool(v) for v in valid],
            "position": [r[0:3] for r in rows], "velocity": [r[3:6] for r in rows], "yaw": [r[6] for r in rows],
            "quaternion": [r[7:11] for r in rows], "pose_age": [r[11] for r in rows], "state": states,
            "onboard_state": onboard, "battery_v": [r[12] for r in rows], "link_quality": [r[13] for r in rows],
            "connected": [bool(c) for c in connected], "target": [r[14:17] for r in rows],
            "cross_track_error": [r[17] for r in rows], "task": tasks, "setpoint_kind": [ks[k] for k in kinds.tolist()],
            "attitude": [r[18:22] for r in rows], "velocity_setpoint": [r[22:25] for r in rows]})


class ReferencePublisher:
    """loop/telemetry.py's TelemetryPublisher.submit as it was."""

    def __init__(self, enc, publish_many, fleet_key, pose_keys, state_keys, setpoint_keys, every=1):
        self.enc, self.publish_many, self.fleet_key, self.every, self.count = enc, publish_many, fleet_key, every, 0
        self.pose_keys, self.state_keys, self.setpoint_keys = pose_keys, state_keys, setpoint_keys

    def submit(self, s):
        enc = self.enc
        t = round(float(s.t), 6)
        states = [STATE_VALUES[c] for c in s.states.tolist()]
        valid = s.valid.tolist()
        keys = [self.fleet_key]
        payloads = [enc.fleet(t, valid, s.position, s.velocity, s.yaw, s.quaternion, s.pose_age, states, s.onboard,
                              s.battery_v, s.link_quality, s.connected.tolist(), s.target, s.cross_track_error,
                              s.tasks, s.kinds, s.attitude, s.velocity_setpoint)]
        if self.count % self.every == 0:
            poses = enc.poses(t, s.position, s.velocity, s.yaw, s.quaternion, s.pose_age)
            state_msgs = enc.states(t, states, s.onboard, s.battery_v, s.link_quality, s.connected.tolist(), s.target,
                                    s.cross_track_error, s.tasks)
            setpoints = enc.setpoints(t, s.kinds, s.attitude, s.velocity_setpoint, np.zeros((len(valid), 3)))
            keys += [k for k, ok in zip(self.pose_keys, valid) if ok] + self.state_keys + self.setpoint_keys
            payloads += [p for p, ok in zip(poses, valid) if ok] + state_msgs + setpoints
        self.count += 1
        self.publish_many(keys, payloads)


AWKWARD = ['c"f%s', "cf\n2", "ü-ß", "%%d", "back\\slash", "a,b],[c", "\x00\x01", '{"type":', "cf%(x)s"]


def fleet_names(n: int, awkward: bool) -> list[str]:
    names = [f"cf{i + 1}" for i in range(n)]
    if awkward:
        names[:len(AWKWARD)] = AWKWARD[:n]
    return names


def snapshot(rng, n: int, t: float, broken: bool) -> TickSnapshot:
    scale = 10.0 ** rng.integers(-7, 8, size=(n, 25)) if broken else np.ones((n, 25))
    x = rng.normal(size=(n, 25)) * scale
    if broken:
        x[rng.random((n, 25)) < 0.1] = np.nan
        x[rng.random((n, 25)) < 0.05] = np.inf
        x[rng.random((n, 25)) < 0.05] = -np.inf
        x[rng.random((n, 25)) < 0.05] = -0.0
        x[rng.random((n, 25)) < 0.05] = 1.7976931348623157e308
    codes = list(CODES.values())
    strings = ["", "flying", "event e1", 'say "hi"', "100%", "line\nbreak", "ünï"]
    return TickSnapshot(
        t=t, valid=rng.random(n) < (0.7 if broken else 1.0), position=x[:, 0:3], velocity=x[:, 3:6], yaw=x[:, 6],
        quaternion=x[:, 7:11], pose_age=x[:, 11], states=rng.choice(codes, n).astype(np.int8),
        onboard=[str(rng.choice(strings)) for _ in range(n)], battery_v=x[:, 12], link_quality=x[:, 13],
        connected=rng.random(n) < 0.8, target=x[:, 14:17], cross_track_error=x[:, 17],
        tasks=[str(rng.choice(strings)) for _ in range(n)], kinds=rng.integers(0, len(SETPOINT_KINDS), n).astype(np.int8),
        attitude=x[:, 18:22], velocity_setpoint=x[:, 22:25])


def encoders(names):
    uris = [f"radio://0/80/2M/E7E7E7E7{i:02X}" for i in range(len(names))]
    bodies = [f"body%{k}" for k in names]
    return TickEncoder(names, uris, bodies), ReferenceEncoder(names, uris, bodies)


@pytest.mark.parametrize("n, broken", [(0, False), (1, False), (1, True), (3, True), (12, True), (50, False),
                                       (50, True), (100, True)])
def test_every_message_is_byte_for_byte_the_reference(n, broken):
    rng = np.random.default_rng(n * 2 + broken)
    new, ref = encoders(fleet_names(n, broken))
    for k in range(25):
        s = snapshot(rng, n, round(1234.5678 + k * 0.01 + rng.normal() * broken, 6), broken)
        states = [STATE_VALUES[c] for c in s.states.tolist()]
        con, valid = s.connected.tolist(), s.valid.tolist()
        fleet_args = (s.t, valid, s.position, s.velocity, s.yaw, s.quaternion, s.pose_age, states, s.onboard,
                      s.battery_v, s.link_quality, con, s.target, s.cross_track_error, s.tasks, s.kinds, s.attitude,
                      s.velocity_setpoint)
        fleet = ref.fleet(*fleet_args)
        assert new.fleet(*fleet_args) == fleet
        poses = ref.poses(s.t, s.position, s.velocity, s.yaw, s.quaternion, s.pose_age)
        assert new.poses(s.t, s.position, s.velocity, s.yaw, s.quaternion, s.pose_age) == poses
        state_args = (s.t, states, s.onboard, s.battery_v, s.link_quality, con, s.target, s.cross_track_error, s.tasks)
        assert new.states(*state_args) == ref.states(*state_args)
        position = rng.normal(size=(n, 3)) * 100 if broken else np.zeros((n, 3))
        assert new.setpoints(s.t, s.kinds, s.attitude, s.velocity_setpoint, position) == ref.setpoints(
            s.t, s.kinds, s.attitude, s.velocity_setpoint, position)
        setpoints = ref.setpoints(s.t, s.kinds, s.attitude, s.velocity_setpoint, np.zeros((n, 3)))
        assert new.tick(*fleet_args) == (fleet, poses, ref.states(*state_args), setpoints)
        assert new.tick(*fleet_args, per_drone=False) == (fleet, [], [], [])
        for p in poses[:3]:
            msg.decode(msg.DronePose, p)
        msg.decode(msg.FleetTelemetry, fleet)


def test_orjson_writes_a_float64_array_as_it_writes_the_python_floats():
    """What `tick` relies on: one orjson call on a cleaned numpy block gives each number's usual text."""
    rng = np.random.default_rng(7)
    rows = np.array([[0.0, -0.0, 1e6, -1e6, 1e-5, 0.1, 1 / 3], [123456.78901, 2.5e-5, 5.0, -7.25, 1e-4, 9.99999e5, 3.0]])
    for x in [rows] + [np.round(rng.normal(size=(50, 25)) * 10.0 ** k, 5) for k in range(-6, 7)]:
        assert orjson.dumps(x, option=orjson.OPT_SERIALIZE_NUMPY) == orjson.dumps(x.tolist())


@pytest.mark.parametrize("every", [1, 3])
def test_the_publisher_sends_the_reference_keys_and_payloads(every):
    rng = np.random.default_rng(every)
    names = fleet_names(20, True)
    new, ref = encoders(names)
    keys = ("gs/fleet/telemetry", [f"gs/drone/{k}/pose" for k in names], [f"gs/drone/{k}/state" for k in names],
            [f"gs/drone/{k}/setpoint" for k in names])
    got: list[tuple[list[str], list[bytes]]] = []
    want: list[tuple[list[str], list[bytes]]] = []
    a = TelemetryPublisher(new, lambda k, p: got.append((list(k), list(p))), *keys, every=every)
    b = ReferencePublisher(ref, lambda k, p: want.append((list(k), list(p))), *keys, every=every)
    for k in range(12):
        s = snapshot(rng, len(names), 5.0 + k * 0.01, broken=k % 2 == 1)
        a.submit(TickSnapshot.from_bytes(s.to_bytes()))
        b.submit(s)
    assert got == want
    assert a.published == 12 and a.messages == sum(len(k) for k, _ in want)


def test_the_string_cache_keeps_small_copies_not_orjson_buffers():
    """Every event's task ("event p2932") is a new string: the cache of their JSON texts kept
    orjson's 4 KB output buffers, 16 MB at its 4,096 entries (the soak's memory growth)."""
    import tracemalloc

    enc = TickEncoder(["cf1"], ["radio://0/80/2M/E7E7E7E701"], ["cf1"])
    enc._texts(["warm"])
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        texts = [enc._texts([f"event p{k}"])[0] for k in range(500)]
        per_entry = (tracemalloc.get_traced_memory()[0] - before) / 500
    finally:
        tracemalloc.stop()
    assert texts[7] == orjson.dumps("event p7")
    assert per_entry < 400, f"{per_entry:.0f} bytes per cached string"
