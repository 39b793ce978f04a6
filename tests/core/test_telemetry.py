"""The tick's telemetry: the fleet-level message, the per-drone rate, the snapshot's wire form."""
import json

import numpy as np

from groundstation.bus import messages as m
from groundstation.bus.tick_encoder import SETPOINT_KINDS, TickEncoder
from groundstation.loop.statemachine import CODES, State
from groundstation.loop.telemetry import TelemetryPublisher, TickSnapshot


def snapshot(t: float, n: int = 3) -> TickSnapshot:
    rng = np.random.default_rng(int(t * 100))
    kinds = np.array([SETPOINT_KINDS.index("attitude")] * (n - 1) + [SETPOINT_KINDS.index("stop")])
    att = rng.normal(size=(n, 4))
    att[-1] = 0.0
    valid = np.ones(n, dtype=bool)
    valid[1] = False
    pos = rng.normal(size=(n, 3))
    pos[1] = np.nan
    return TickSnapshot(t=t, valid=valid, position=pos, velocity=rng.normal(size=(n, 3)), yaw=rng.normal(size=n),
                        quaternion=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)), pose_age=np.array([0.01, np.inf, 0.0]),
                        states=np.array([CODES[State(s)] for s in ("hovering", "lost", "emergency")], dtype=np.int8),
                        onboard=["flying", "", "crashed"], battery_v=np.array([3.9, float("nan"), 3.7]),
                        link_quality=np.array([1.0, 0.0, 0.8]), connected=np.array([True, False, True]),
                        target=np.zeros((n, 3)), cross_track_error=np.array([0.01, 0.0, 0.0]),
                        tasks=["event e1", "", ""], kinds=kinds, attitude=att, velocity_setpoint=np.zeros((n, 3)))


def sink():
    got: list[tuple[str, bytes]] = []
    return got, lambda keys, payloads: got.extend(zip(keys, payloads))


def publisher(publish, every=1):
    names = ["cf1", "cf2", "cf3"]
    enc = TickEncoder(names, ["udp://a", "udp://b", "udp://c"], names)
    return TelemetryPublisher(enc, publish, "gs/fleet/telemetry", [f"gs/drone/{n}/pose" for n in names],
                              [f"gs/drone/{n}/state" for n in names], [f"gs/drone/{n}/setpoint" for n in names],
                              every=every)


def test_the_fleet_message_matches_the_per_drone_messages_and_its_schema():
    got, publish = sink()
    publisher(publish).submit(snapshot(1.0))
    by_key: dict[str, list[bytes]] = {}
    for k, p in got:
        by_key.setdefault(k, []).append(p)
    assert "gs/drone/cf2/pose" not in by_key  # no pose fix, no DronePose
    fleet = m.decode(m.FleetTelemetry, by_key["gs/fleet/telemetry"][0])
    assert set(json.loads(by_key["gs/fleet/telemetry"][0])) == set(m.json_schema(m.FleetTelemetry)["properties"])
    assert fleet.names == ["cf1", "cf2", "cf3"] and fleet.valid == [True, False, True]
    for i, name in enumerate(fleet.names):
        state = m.decode(m.DroneState, by_key[f"gs/drone/{name}/state"][0])
        sp = m.decode(m.Setpoint, by_key[f"gs/drone/{name}/setpoint"][0])
        assert (fleet.state[i], fleet.onboard_state[i], fleet.battery_v[i], fleet.task[i]) == (
            state.state, state.onboard_state, state.battery_v, state.task)
        assert fleet.setpoint_kind[i] == sp.kind and fleet.attitude[i] == [sp.roll, sp.pitch, sp.yaw_rate, sp.thrust]
        if fleet.valid[i]:
            pose = m.decode(m.DronePose, by_key[f"gs/drone/{name}/pose"][0])
            assert fleet.position[i] == pose.position and fleet.yaw[i] == pose.yaw
    assert fleet.position[1] == [0.0, 0.0, 0.0] and fleet.pose_age[1] == 1e6  # NaN / inf made finite


def test_per_drone_keys_every_kth_tick_the_fleet_message_every_tick():
    got, publish = sink()
    pub = publisher(publish, every=4)
    for k in range(8):
        pub.submit(snapshot(k * 0.01))
    keys = [k for k, _ in got]
    assert keys.count("gs/fleet/telemetry") == 8
    assert keys.count("gs/drone/cf1/state") == 2 and keys.count("gs/drone/cf3/setpoint") == 2


def test_a_snapshot_through_its_wire_form_publishes_the_same_bytes():
    direct, p1 = sink()
    wired, p2 = sink()
    a, b = publisher(p1), publisher(p2)
    for k in range(20):
        s = snapshot(k * 0.01)
        a.submit(s)
        b.submit(TickSnapshot.from_bytes(s.to_bytes()))
    assert wired == direct and len(direct) > 20
    back = TickSnapshot.from_bytes(snapshot(0.5).to_bytes())
    assert back.tasks == ["event e1", "", ""] and back.onboard == ["flying", "", "crashed"]
    assert np.isnan(back.position[1]).all() and back.pose_age[1] == np.inf and back.connected.tolist() == [True, False, True]
