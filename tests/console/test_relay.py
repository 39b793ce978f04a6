"""The console's bridge logic without a browser: throttling, bounded rings, request building, origin check."""
from __future__ import annotations

import json
import time
import urllib.request

import numpy as np
import pytest
import websockets
from websockets.sync.client import connect

from groundstation.bus import messages as m
from groundstation.bus.regions import Regions, decode_regions, encode, rle_decode, rle_encode
from groundstation.console import build_request, start_console
from groundstation.console.relay import Relay, frame
from groundstation.core.errors import UserError


def pose(name: str, t: float) -> bytes:
    return m.encode(m.DronePose(t=t, name=name, position=[t, 0.0, 0.5], velocity=[0.0] * 3, yaw=0.0,
                                quaternion=[0.0, 0.0, 0.0, 1.0]))


def test_poses_are_throttled_to_the_latest_per_drone():
    r = Relay("gs")
    c = r.add_client()
    for k in range(1000):  # 10 s of 100 Hz ticks for 2 drones between two sends
        r.feed("gs/drone/cf1/pose", pose("cf1", k * 0.01))
        r.feed("gs/drone/cf2/pose", pose("cf2", k * 0.01))
        r.feed("gs/drone/cf1/setpoint", b'{"type":"gs.Setpoint"}')
    out = r.collect(c)
    assert sorted(k for k, _ in out) == ["gs/drone/cf1/pose", "gs/drone/cf2/pose"]
    assert json.loads(dict(out)["gs/drone/cf1/pose"])["t"] == pytest.approx(9.99)
    assert r.collect(c) == []  # nothing new: nothing sent
    r.feed("gs/drone/cf1/pose", pose("cf1", 10.0))
    assert [k for k, _ in r.collect(c)] == ["gs/drone/cf1/pose"]


def test_events_go_through_a_bounded_ring_and_new_clients_get_the_latest_state():
    r = Relay("lab/a", ring_size=100)
    slow = r.add_client()
    for k in range(300):
        r.feed(f"lab/a/events/e{k}", m.encode(m.EventStatus(t=k, id=f"e{k}", position=[1.0, 1.0], m=1, service=1.0,
                                                             arrival=k, status="queued")))
    r.feed("lab/a/drone/cf1/cmd/reply", b"{}")  # command echoes are not forwarded
    r.feed("lab/a/events/new", b"{}")
    out = r.collect(slow)
    assert len(out) == 100 and slow.dropped == 200
    assert out[0][0] == "lab/a/events/e200" and out[-1][0] == "lab/a/events/e299"  # oldest dropped first
    fresh = r.add_client()  # sees the latest status of every event at once
    assert len(r.collect(fresh)) == 300
    parsed = json.loads(frame(out[:2]))
    assert parsed[0]["k"] == "lab/a/events/e200" and parsed[0]["m"]["id"] == "e200"


def test_feed_is_cheap_and_never_blocks_with_many_clients():
    r = Relay("gs")
    clients = [r.add_client() for _ in range(20)]
    payload = m.encode(m.Coverage(t=0.0, uavs=["cf1"], positions=[[1.0, 1.0, 0.5]], cost=1.0))
    p = pose("cf1", 1.0)
    t0 = time.perf_counter()
    for _ in range(10_000):
        r.feed("gs/drone/cf1/pose", p)
    per_pose = (time.perf_counter() - t0) / 10_000
    t0 = time.perf_counter()
    for _ in range(2_000):
        r.feed("gs/group/coverage", payload)
    per_event = (time.perf_counter() - t0) / 2_000
    assert per_pose < 50e-6 and per_event < 500e-6, (per_pose, per_event)
    assert all(len(c.ring) == 2_000 for c in clients)


def test_build_request_is_the_cli_command_and_rejects_bad_input():
    key, cmd = build_request({"op": "cmd", "target": "cf2", "command": {"action": "goto", "position": [1, 2, 0.5]}}, "gs")
    assert key == "gs/drone/cf2/cmd" and cmd == m.Command(action="goto", position=[1.0, 2.0, 0.5])
    key, cmd = build_request({"op": "cmd", "target": "fleet", "command": {"action": "estop"}}, "gs")
    assert key == "gs/fleet/cmd" and cmd.action == "estop"
    key, ev = build_request({"op": "event", "request": {"position": [1.0, 3.0], "m": 2, "service": 4.0}}, "gs")
    assert key == "gs/events/new" and ev == m.EventRequest(position=[1.0, 3.0], m=2, service=4.0)
    for bad, why in [({"op": "cmd", "target": "*", "command": {"action": "estop"}}, "target"),
                     ({"op": "cmd", "target": "cf1/**", "command": {"action": "estop"}}, "target"),
                     ({"op": "cmd", "target": "cf1", "command": {"action": "goto", "position": "x"}}, "position"),
                     ({"op": "cmd", "target": "cf1", "command": {"action": "goto", "bogus": 1}}, "bogus"),
                     ({"op": "event", "request": {"position": [1.0, 2.0], "m": "two"}}, "m"),
                     ({"op": "shell"}, "unknown operation")]:
        with pytest.raises(UserError, match=why):
            build_request(bad, "gs")


def test_regions_round_trip_and_validation():
    rng = np.random.default_rng(4)
    z1 = rng.integers(-1, 3, size=(30, 20))
    z1[:10] = 2
    r = Regions.from_arrays(1.0, z1, None, 0.1, ["a", "b", "c"])
    assert np.array_equal(rle_decode(rle_encode(z1)), z1.ravel())
    back = decode_regions(encode(r))
    assert np.array_equal(back.grid("z1"), z1) and (back.grid("z2") == -1).all()
    plain = Regions.from_arrays(1.0, z1, z1, 0.1, ["a", "b", "c"], encoding="plain")
    assert np.array_equal(decode_regions(encode(plain)).grid("z2"), z1)
    bad = json.loads(encode(r))
    bad["z1"][-1] += 1  # run lengths no longer add up to the grid
    with pytest.raises(UserError, match="add up to 600"):
        decode_regions(json.dumps(bad))
    bad = json.loads(encode(r))
    bad["uavs"] = ["a"]
    with pytest.raises(UserError, match="owner indices"):
        decode_regions(json.dumps(bad))


class _NoBus:
    """A bus without a station: requests time out the way Bus.request does."""

    class keys:
        prefix = "gs"

    def subscribe(self, keyexpr, cb):
        return None

    def request(self, key, msg, timeout):
        raise UserError(f"{key}: no reply within {timeout:g} s (is a station running on this bus?)")


def test_cross_origin_websocket_is_refused_and_no_station_gives_an_error_reply():
    server = start_console(_NoBus())
    try:
        ws_url = server.url.replace("http", "ws") + "ws"
        with pytest.raises(websockets.exceptions.InvalidStatus) as exc:
            connect(ws_url, origin="http://evil.example", open_timeout=5)
        assert exc.value.response.status_code == 403
        with connect(ws_url, origin=server.url.rstrip("/"), open_timeout=5) as ws:
            ws.send(json.dumps({"id": 9, "op": "cmd", "target": "fleet", "command": {"action": "estop"}}))
            reply = json.loads(ws.recv(timeout=10))
            assert reply["reply"] == 9 and reply["ok"] is False and "no reply" in reply["message"]
            ws.send("not json")
            assert json.loads(ws.recv(timeout=5))["ok"] is False
        assert urllib.request.urlopen(server.url + "console.js", timeout=5).headers["Content-Type"].startswith("text/javascript")
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(server.url + "../groundstation/bus.py", timeout=5)
    finally:
        server.close()
    server.close()  # idempotent


def test_regions_from_tessellation_ranks():
    from groundstation.core.arena import Arena as Geometry
    from groundstation.core.arena import Box
    from groundstation.coverage.tessellation import ranks_from_times

    a = Geometry(size=[2.0, 1.0], resolution=0.25, obstacles=[Box(min=[0.9, 0.0], max=[1.1, 0.3])])
    free = a.free_mask
    cells = a.centres[free.ravel()]
    uavs = np.array([[0.25, 0.5], [1.75, 0.5]])
    T = np.linalg.norm(cells[:, None, :] - uavs[None], axis=-1)  # straight-line travel times at 1 m/s
    r = Regions.from_ranks(3.0, ranks_from_times(T, 2), free, a.resolution, ["cf1", "cf2"])
    z1, z2 = decode_regions(encode(r)).grid("z1"), decode_regions(encode(r)).grid("z2")
    assert z1.shape == (8, 4) and (z1[~free] == -1).all() and (z2[~free] == -1).all()
    assert (z1[:4][free[:4]] == 0).all() and (z1[4:][free[4:]] == 1).all()  # left half cf1, right half cf2
    assert (z2[free] == 1 - z1[free]).all()  # with two UAVs Z^2 is the other one's Z^1
