"""Message encoding, decoding errors, JSON Schemas and the key space."""
from __future__ import annotations

import json

import pytest

from groundstation.bus import messages as m
from groundstation.bus.keys import Keys
from groundstation.core.errors import UserError


def sample(cls):
    return {
        m.DronePose: m.DronePose(t=1.0, name="cf1", position=[1, 2, 3], velocity=[0, 0, 0], yaw=0.1, quaternion=[0, 0, 0, 1]),
        m.DroneState: m.DroneState(t=1.0, name="cf1", state="idle", onboard_state="ready", battery_v=4.1, link_quality=1.0,
                                   connected=True, target=[0, 0, 0]),
        m.Setpoint: m.Setpoint(t=1.0, name="cf1", kind="attitude", thrust=0.3),
        m.Path: m.Path(t=1.0, name="cf1", waypoints=[[0, 0, 0], [1, 1, 1]], speeds=[0.5]),
        m.Command: m.Command(action="goto", position=[1, 1, 1]),
        m.Reply: m.Reply(ok=True, message="fine", data={"id": 3}),
        m.EventRequest: m.EventRequest(position=[1.0, 2.0], m=2, service=3.0),
        m.EventStatus: m.EventStatus(t=1.0, id="e1", position=[1, 2], m=1, service=2, arrival=0.5, status="queued"),
        m.Coverage: m.Coverage(t=1.0, uavs=["cf1"], positions=[[1, 1]], cost=1.5),
        m.ClockStatus: m.ClockStatus(t=3.0),
        m.FleetTelemetry: m.FleetTelemetry(
            t=1.0, names=["cf1"], valid=[True], position=[[1.0, 2.0, 0.5]], velocity=[[0.0, 0.1, 0.0]], yaw=[0.2],
            quaternion=[[0.0, 0.0, 0.1, 0.99]], pose_age=[0.01], state=["hovering"], onboard_state=["flying"],
            battery_v=[3.9], link_quality=[1.0], connected=[True], target=[[1.0, 2.0, 0.5]], cross_track_error=[0.01],
            task=[""], setpoint_kind=["attitude"], attitude=[[0.01, 0.0, 0.0, 0.31]], velocity_setpoint=[[0.0, 0.0, 0.0]]),
        m.Alert: m.Alert(t=1.0, drone="cf1", kind="link_lost", text="gone"),
        m.RefusedRequest: m.RefusedRequest.of(b'{"action": 1e999}', "number 1e999 is out of range"),
    }[cls]


@pytest.mark.parametrize("cls", list(m.MESSAGE_TYPES.values()))
def test_round_trip_and_schema(cls):
    msg = sample(cls)
    data = m.encode(msg)
    back = m.decode(cls, data)
    assert json.loads(m.encode(back)) == json.loads(data)
    schema = m.json_schema(cls)
    obj = json.loads(data)
    assert set(obj) <= set(schema["properties"])
    assert set(schema["required"]) <= set(obj)
    assert schema["title"] == obj["type"]


@pytest.mark.parametrize("payload,problem", [
    (b"not json", "not valid JSON"),
    (b"[1,2]", "expected a JSON object"),
    (b'{"type":"gs.Clock","v":1}', "t: missing required field"),
    (b'{"type":"gs.Clock","v":1,"t":"now"}', "t: expected a number"),
    (b'{"type":"gs.Clock","v":1,"t":NaN}', "not valid JSON"),
    (b'{"type":"gs.Clock","v":1,"t":1e999}', "finite"),
    (b'{"type":"gs.Clock","v":2,"t":1}', "schema version"),
    (b'{"type":"gs.Alert","v":1,"t":1}', "expected 'gs.Clock'"),
    (b'{"type":"gs.Clock","v":1,"t":1,"x":2}', "x: unknown key"),
    (b'\xff\xfe', "not valid JSON"),
])
def test_decode_errors_are_one_line(payload, problem):
    with pytest.raises(UserError) as exc:
        m.decode(m.ClockStatus, payload, where="gs/clock")
    assert problem in str(exc.value) and "\n" not in str(exc.value)


def test_key_space():
    k = Keys("lab/a")
    assert k.pose("cf1") == "lab/a/drone/cf1/pose"
    assert k.drone_cmd("cf1") == "lab/a/drone/cf1/cmd"
    assert k.event("e12") == "lab/a/events/e12" and k.event_new == "lab/a/events/new"
    assert k.coverage == "lab/a/group/coverage" and k.clock == "lab/a/clock"
    assert k.message_type("lab/a/drone/cf1/state") is m.DroneState
    assert k.message_type("lab/a/drone/cf1/setpoint") is m.Setpoint
    assert k.message_type("lab/a/events/e7") is m.EventStatus
    assert k.message_type("lab/a/events/new") is None
    assert k.message_type("other/drone/cf1/pose") is None
    assert k.message_type("lab/a/alerts") is m.Alert


def test_fast_encoders_match_the_schema():
    import numpy as np

    from groundstation.bus.tick_encoder import SETPOINT_KINDS, TickEncoder, clean
    c = clean(np.array([[1, 2, 3], [np.nan, np.inf, -np.inf]]))
    assert c == [[1.0, 2.0, 3.0], [0.0, 1e6, -1e6]]
    enc = TickEncoder(["cf1", 'c"f%s'], ["radio://0/80/2M/E7E7E7E701", "udp://x"], ["cf1", "body"])
    poses = enc.poses(1.5, np.array([[1, 2, 3], [np.nan, 0, 0]]), np.array([[0.1, 0, 0], [0, 0, 0]]),
                      np.array([0.0, 1.234567]), np.tile([0.0, 0.0, 0.0, 1.0], (2, 1)), np.array([1e9, 0.01]))
    assert json.loads(poses[0]) == json.loads(m.encode(m.DronePose(1.5, "cf1", [1.0, 2.0, 3.0], [0.1, 0.0, 0.0], 0.0,
                                                                     [0.0, 0.0, 0.0, 1.0], 1e6)))
    p = m.decode(m.DronePose, poses[1])
    assert p.name == 'c"f%s' and p.position == [0.0, 0.0, 0.0] and p.yaw == 1.23457 and p.pose_age == 0.01
    states = enc.states(2.0, ["hovering", "idle"], ["flying", "locked"], [float("nan"), 3.91234], [0.9, 1.0],
                        [True, False], np.array([[1.0, 1.0, 0.5], [0, 0, 0]]), np.array([0.01, 0.0]),
                        ["event e1", 'say "hi"'])
    s0 = m.decode(m.DroneState, states[0])
    assert s0 == m.DroneState(2.0, "cf1", "hovering", "flying", 0.0, 0.9, True, [1.0, 1.0, 0.5], 0.01,
                              "radio://0/80/2M/E7E7E7E701", "cf1", "event e1")
    s1 = m.decode(m.DroneState, states[1])
    assert s1.name == 'c"f%s' and s1.battery_v == 3.912 and not s1.connected and s1.task == 'say "hi"'
    assert s1.uri == "udp://x" and s1.mocap_body == "body"
    kinds = np.array([SETPOINT_KINDS.index("attitude"), SETPOINT_KINDS.index("velocity")])
    sps = enc.setpoints(3.0, kinds, np.array([[0.1, -0.2, 0.0, 0.3], [0, 0, 0, 0]]),
                        np.array([[0, 0, 0], [0.5, 0, -0.1]]), np.zeros((2, 3)))
    assert m.decode(m.Setpoint, sps[0]) == m.Setpoint(3.0, "cf1", "attitude", 0.1, -0.2, 0.0, 0.3)
    assert m.decode(m.Setpoint, sps[1]) == m.Setpoint(3.0, 'c"f%s', "velocity", velocity=[0.5, 0.0, -0.1])
    for payload, cls in [(poses[0], m.DronePose), (states[0], m.DroneState), (sps[1], m.Setpoint)]:
        assert set(json.loads(payload)) == set(m.json_schema(cls)["properties"])



def test_alerts_encoded_in_one_pass_are_the_bytes_of_encode():
    alerts = [m.Alert(t=12.345678, drone="cf1", kind="sim.thrust_unlocked", text="zero-thrust setpoint received"),
              m.Alert(t=0.0, drone="", kind="crash", text='drone "cf2" hit the floor at 1.2 m/s: ärger',
                      severity="critical"),
              m.Alert(t=1e-05, drone="cf3", kind="x", text="", severity="info"),
              m.Alert(t=7.0, drone="c\\f\n", kind="k", text="\u2603 \x00")]
    fast = m.encode_alerts(alerts)
    assert fast[0] == m.encode(alerts[0])  # the simulator's: byte for byte
    assert [json.loads(p) for p in fast] == [json.loads(m.encode(a)) for a in alerts]  # the rest: the same JSON
    assert [m.decode(m.Alert, p) for p in m.encode_alerts(alerts)] == alerts
    with pytest.raises(ValueError):  # a NaN time is refused as `encode` refuses it
        m.encode_alerts([m.Alert(t=float("nan"), drone="cf1", kind="k", text="t")])
