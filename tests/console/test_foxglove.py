"""Foxglove: the schema translator, the live server (spoken to with the Foxglove WebSocket protocol), MCAP export."""
from __future__ import annotations

import asyncio
import json
import struct
import threading
import time

import foxglove
import numpy as np
import pytest
import websockets

from groundstation.app.config import BusSection
from groundstation.bus import messages as m
from groundstation.bus.keys import Keys
from groundstation.bus.regions import ArenaMap, Regions
from groundstation.bus.session import Bus
from groundstation.interop.foxglove_live import FoxgloveLive, export_mcap
from groundstation.interop.foxglove_schemas import SCHEMAS, region_runs, translate
from groundstation.recording.reader import read_messages, summarize
from groundstation.recording.recorder import McapRecorder


def pose(name="cf1", t=1.25, p=(1.0, 2.0, 0.5), yaw=0.0, q=(0.0, 0.0, 0.0, 1.0)):
    return m.encode(m.DronePose(t=t, name=name, position=list(p), velocity=[0.0] * 3, yaw=yaw, quaternion=list(q)))


def test_pose_becomes_pose_in_frame_and_transform():
    out = translate("gs/drone/cf1/pose", pose(yaw=np.pi / 2), time_offset=1000.0)
    assert [(o[0], o[1]) for o in out] == [("/drones/cf1/pose", "foxglove.PoseInFrame"), ("/tf", "foxglove.FrameTransform")]
    p = json.loads(out[0][3])
    assert p["timestamp"] == {"sec": 1001, "nsec": 250_000_000} and p["frame_id"] == "world"
    assert p["pose"]["position"] == {"x": 1.0, "y": 2.0, "z": 0.5}
    o = p["pose"]["orientation"]  # identity mocap quaternion disagrees with the yaw estimate: the yaw wins
    assert abs(o["z"] - np.sin(np.pi / 4)) < 1e-9 and abs(o["w"] - np.cos(np.pi / 4)) < 1e-9
    tf = json.loads(out[1][3])
    assert tf["parent_frame_id"] == "world" and tf["child_frame_id"] == "cf1" and tf["translation"]["y"] == 2.0
    for _, name, schema, data in out:  # every required field of the schema is present
        assert set(schema["required"]) <= set(json.loads(data))
        assert schema is SCHEMAS[name]


def test_scene_updates_for_arena_regions_paths_events():
    arena = translate("gs/group/arena", m.encode(ArenaMap(t=0.0, size=[4.0, 4.0], resolution=0.1,
                                                         obstacles=[[[1.8, 1.8], [2.2, 2.2]]], ceiling=2.0)))
    (topic, name, _, data), = arena
    e = json.loads(data)["entities"][0]
    assert topic == "/scene/arena" and name == "foxglove.SceneUpdate"
    assert e["cubes"][0]["size"] == pytest.approx({"x": 0.4, "y": 0.4, "z": 2.0})
    assert e["lines"][0]["type"] == 1 and len(e["lines"][0]["points"]) == 4
    z1 = np.zeros((40, 40), int)
    z1[20:] = 1
    z1[18:22, 18:22] = -1
    reg = json.loads(translate("gs/group/regions", m.encode(Regions.from_arrays(1.0, z1, (z1 + 1) % 2 - (z1 < 0) * 2, 0.1, ["a", "b"])))[0][3])
    cubes = reg["entities"][0]["cubes"]
    area = sum(c["size"]["x"] * c["size"]["y"] for c in cubes)
    assert area == pytest.approx((1600 - 16) * 0.01)  # every owned cell covered once, holes left out
    assert [e["id"] for e in reg["entities"]] == ["regions/z1", "regions/z2"]
    path = json.loads(translate("gs/drone/cf2/path", m.encode(m.Path(t=2.0, name="cf2", waypoints=[[0, 0, 0.5], [1, 1, 0.5], [2, 1, 0.5]],
                                                                       speeds=[0.5, 0.5])))[0][3])
    assert path["entities"][0]["id"] == "path/cf2" and len(path["entities"][0]["lines"][0]["points"]) == 3
    gone = json.loads(translate("gs/drone/cf2/path", m.encode(m.Path(t=3.0, name="cf2", waypoints=[], speeds=[])))[0][3])
    assert gone["entities"] == [] and gone["deletions"][0]["id"] == "path/cf2"
    ev = json.loads(translate("gs/events/4", m.encode(m.EventStatus(t=1.0, id="e4", position=[1.0, 3.0], m=2, service=5.0, arrival=1.0,
                                                                     status="in_service", uavs=["cf1", "cf3"])))[0][3])
    assert ev["entities"][0]["id"] == "event/e4" and "in_service" in ev["entities"][0]["texts"][0]["text"]
    assert translate("gs/drone/cf1/setpoint", b'{"type":"gs.Setpoint"}') == []
    assert translate("gs/drone/cf1/pose", b"not json") == []
    assert translate("gs/drone/cf1/pose", b'{"type":"gs.DronePose","name":"cf1"}') == []  # malformed: nothing


def test_region_runs_never_cross_rows():
    g = np.array([[0, 0, 1], [1, 1, 1], [-1, 2, 2]])
    i, j0, n, o = region_runs(g)
    assert list(zip(i, j0, n, o)) == [(0, 0, 2, 0), (0, 2, 1, 1), (1, 0, 3, 1), (2, 1, 2, 2)]


def run_in_thread(coro, timeout: float = 30.0):
    """asyncio.run in a fresh thread: Playwright's sync API keeps an event loop in the main thread."""
    box: dict = {}

    def target() -> None:
        try:
            box["value"] = asyncio.run(coro)
        except BaseException as exc:
            box["error"] = exc

    th = threading.Thread(target=target, daemon=True)
    th.start()
    th.join(timeout)
    assert not th.is_alive(), "client did not finish"
    if "error" in box:
        raise box["error"]
    return box["value"]


async def _foxglove_client(url: str, topics: set[str], want: dict[str, int], timeout: float):
    """Speak the Foxglove WebSocket protocol: read advertisements, subscribe, collect messageData."""
    got: dict[str, list[dict]] = {t: [] for t in topics}
    channels: dict[int, dict] = {}
    subs: dict[int, str] = {}
    # foxglove-sdk 0.30 names the protocol foxglove.sdk.v1 (the successor of foxglove.websocket.v1,
    # same framing: JSON control ops, binary messageData with opcode 0x01); offer both as the app does
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"], open_timeout=5) as ws:
        assert ws.subprotocol in ("foxglove.sdk.v1", "foxglove.websocket.v1")
        deadline = time.monotonic() + timeout
        server_info = None
        while time.monotonic() < deadline and not all(len(v) >= want.get(t, 1) for t, v in got.items()):
            raw = await asyncio.wait_for(ws.recv(), timeout=max(0.01, deadline - time.monotonic()))
            if isinstance(raw, str):
                msg = json.loads(raw)
                if msg["op"] == "serverInfo":
                    server_info = msg
                elif msg["op"] == "advertise":
                    new = []
                    for ch in msg["channels"]:
                        channels[ch["id"]] = ch
                        if ch["topic"] in topics and ch["topic"] not in subs.values():
                            sid = len(subs) + 1
                            subs[sid] = ch["topic"]
                            new.append({"id": sid, "channelId": ch["id"]})
                    if new:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
            else:
                assert raw[0] == 0x01  # messageData
                sid, log_time = struct.unpack_from("<IQ", raw, 1)
                got[subs[sid]].append({"log_time": log_time, "data": json.loads(raw[13:])})
    by_topic = {ch["topic"]: ch for ch in channels.values()}
    return server_info, by_topic, got


def test_live_server_speaks_foxglove_protocol_with_advertised_schemas(station):
    bus = Bus(BusSection(listen=[], connect=[station.endpoint], prefix="gs"), listen=[])
    live = FoxgloveLive(bus, port=0)
    try:
        topics = {"/drones/cf1/pose", "/tf", "/scene/arena", "/drones/cf2/state"}
        info, chans, got = run_in_thread(_foxglove_client(live.url, topics, want={"/drones/cf1/pose": 3, "/tf": 3}, timeout=30), timeout=40)
    finally:
        live.close()
        bus.close()
    assert info is not None and info["name"] == "groundstation"
    assert chans["/drones/cf1/pose"]["schemaName"] == "foxglove.PoseInFrame"
    assert chans["/tf"]["schemaName"] == "foxglove.FrameTransform"
    assert chans["/scene/arena"]["schemaName"] == "foxglove.SceneUpdate"
    for t in topics:
        ch = chans[t]
        assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema"
        schema = json.loads(ch["schema"])
        for msg in got[t]:
            assert set(schema.get("required", [])) <= set(msg["data"]), t
    poses = [g["data"] for g in got["/drones/cf1/pose"]]
    assert len(poses) >= 3
    xs = [p["pose"]["position"]["x"] for p in poses]
    assert xs == pytest.approx([0.5] * len(xs)), xs  # cf1 rests at (0.5, 0.5)
    stamps = [p["timestamp"]["sec"] + p["timestamp"]["nsec"] / 1e9 for p in poses]
    now = time.time()
    assert all(abs(s - now) < 60 for s in stamps), (now, stamps)  # station time mapped onto the wall clock
    assert got["/drones/cf2/state"][0]["data"]["type"] == "gs.DroneState"


def test_export_adds_foxglove_channels_to_a_recording(tmp_path):
    src, dst = tmp_path / "run.mcap", tmp_path / "run-foxglove.mcap"
    rec = McapRecorder(src, Keys("gs"))
    for k in range(20):
        rec.write("gs/drone/cf1/pose", pose(t=k * 0.1, p=(0.1 * k, 1.0, 0.5)), 1_000_000_000 + k * 100_000_000)
    rec.write("gs/group/arena", m.encode(ArenaMap(t=2.0, size=[4.0, 4.0], resolution=0.1)), 3_000_000_000)
    rec.close()
    added = export_mcap(src, dst, read_messages)
    assert added == 41
    s = summarize(dst)
    assert not s.truncated
    assert s.counts["gs/drone/cf1/pose"] == 20 and s.counts["/drones/cf1/pose"] == 20 and s.counts["/tf"] == 20
    assert s.schemas["/drones/cf1/pose"] == "foxglove.PoseInFrame" and s.schemas["/scene/arena"] == "foxglove.SceneUpdate"
    xs = [json.loads(d)["pose"]["position"]["x"] for t, _, d in read_messages(dst, {"/drones/cf1/pose"})]
    assert xs == pytest.approx([0.1 * k for k in range(20)])


def test_alerts_become_foxglove_log_lines_with_a_level_per_severity():
    levels = {}
    for sev in ("info", "warning", "critical"):
        (topic, name, schema, data), = translate("gs/alerts", m.encode(m.Alert(t=2.5, drone="cf2" if sev != "info" else "",
                                                                                 kind="battery_low", text="3.3 V", severity=sev)), 100.0)
        log = json.loads(data)
        assert topic == "/alerts" and name == "foxglove.Log" and schema is SCHEMAS["foxglove.Log"]
        assert set(schema["required"]) <= set(log) and log["message"] == "battery_low: 3.3 V"
        assert log["timestamp"] == {"sec": 102, "nsec": 500_000_000}
        levels[sev] = (log["level"], log["name"])
    assert levels == {"info": (2, "gs.fleet"), "warning": (3, "gs.cf2"), "critical": (4, "gs.cf2")}  # INFO, WARNING, ERROR
    consts = {c["title"]: c["const"] for c in SCHEMAS["foxglove.Log"]["properties"]["level"]["oneOf"]}
    assert consts == {"UNKNOWN": 0, "DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5}


def station_messages(n: int = 30) -> list[tuple[str, bytes, int]]:
    """A few seconds of what a station publishes: poses, states, a path, an alert, the arena."""
    out = []
    for k in range(n):
        t = k * 0.1
        out.append(("gs/drone/cf1/pose", pose(t=t, p=(0.1 * k, 1.0, 0.5)), 1_000_000_000 + k * 100_000_000))
        out.append(("gs/drone/cf1/state", m.encode(m.DroneState(t=t, name="cf1", state="flying", onboard_state="flying",
                                                                 battery_v=4.0, link_quality=1.0, connected=True,
                                                                 target=[1.0, 1.0, 0.5], cross_track_error=0.01 * k)), 1_000_000_000 + k * 100_000_000))
    out.append(("gs/drone/cf1/path", m.encode(m.Path(t=0.5, name="cf1", waypoints=[[0, 0, 0.5], [1, 1, 0.5]], speeds=[0.5])),
                1_500_000_000))
    out.append(("gs/alerts", m.encode(m.Alert(t=1.0, drone="cf1", kind="geofence", text="x")), 2_000_000_000))
    out.append(("gs/group/arena", m.encode(ArenaMap(t=2.0, size=[4.0, 4.0], resolution=0.1)), 3_000_000_000))
    return out


def test_export_never_duplicates_what_a_recording_carries(tmp_path):
    """A station recording (with its Foxglove view) exports with every topic once and nothing added;
    a bus recording without the view gets exactly one copy of each view topic."""
    with_view, without = tmp_path / "station.mcap", tmp_path / "bus.mcap"
    for path, view in ((with_view, translate), (without, None)):
        rec = McapRecorder(path, Keys("gs"), foxglove_offset=1000.0 if view else None, view=view)
        for key, payload, t in station_messages():
            rec.write(key, payload, t)
        rec.close()
    src = summarize(with_view).counts
    assert "/drones/cf1/pose" in src and "/alerts" in src and "/drones/cf1/state" in src
    assert export_mcap(with_view, tmp_path / "a.mcap", read_messages) == 0
    out = summarize(tmp_path / "a.mcap")
    assert out.counts == src  # the same topics, each message once
    assert out.schemas["/drones/cf1/pose"] == "foxglove.PoseInFrame" and out.schemas["/alerts"] == "foxglove.Log"
    added = export_mcap(without, tmp_path / "b.mcap", read_messages)
    b = summarize(tmp_path / "b.mcap").counts
    assert added > 0 and b["/alerts"] == 1 and b["/scene/arena"] == 1 and b["/drones/cf1/pose"] == 30 and b["/tf"] == 30
    assert b["gs/alerts"] == 1 and b["/drones/cf1/state"] == 30


def test_shipped_layout_names_topics_that_recordings_and_the_live_view_both_have(tmp_path):
    from pathlib import Path

    from groundstation.interop.foxglove_live import FoxgloveSink, layout_json

    shipped = Path(__file__).resolve().parents[2] / "config" / "foxglove-layout.json"
    assert shipped.read_text() == layout_json(["cf1", "cf2", "cf3", "cf4"])  # the file is what the code writes
    layout = json.loads(layout_json(["cf1"]))
    panels = {}

    def walk(node):
        if isinstance(node, dict):
            if "panelType" in node:
                panels.setdefault(node["panelType"], []).append(node["config"])
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(layout)
    wanted = {s["value"].split(".")[0] for p in panels["Plot"] for s in p["paths"]}
    wanted |= {p["topicToRender"] for p in panels["Log"]}
    wanted |= {t for p in panels["ThreeDee"] for t in p["topics"]} - {"/scene/regions", "/scene/events", "/scene/coverage"}
    assert {"/drones/cf1/state", "/alerts", "/drones/cf1/pose", "/scene/arena", "/scene/paths"} <= wanted
    rec = McapRecorder(tmp_path / "r.mcap", Keys("gs"), foxglove_offset=1000.0, view=translate)
    for key, payload, t in station_messages():
        rec.write(key, payload, t)
    rec.close()
    recorded = set(summarize(tmp_path / "r.mcap").counts)
    live = FoxgloveSink(foxglove.Context())
    for key, payload, _ in station_messages():
        live.feed(key, payload)
    assert wanted <= recorded, wanted - recorded
    assert wanted <= set(live.channels), wanted - set(live.channels)
    # the plotted fields are numbers in both
    state = [json.loads(d) for _, _, d in read_messages(tmp_path / "r.mcap", {"/drones/cf1/state"})]
    assert len(state) >= 20 and all(isinstance(s["cross_track_error"], float) for s in state)  # 10 Hz view of 10 Hz input


def test_the_reference_client_offering_only_foxglove_websocket_v1_is_served(station):
    """@foxglove/ws-protocol's FoxgloveClient (node), which offers only the old protocol name, connects,
    subscribes and decodes messages; a client offering no Foxglove protocol is refused."""
    import subprocess

    from tests.console.node_tools import node_tools

    folder = node_tools()
    bus = Bus(BusSection(listen=[], connect=[station.endpoint], prefix="gs"), listen=[])
    live = FoxgloveLive(bus, port=0)
    try:
        r = subprocess.run(["node", "--experimental-websocket", "--no-warnings", str(folder / "ws_client.mjs"), live.url,
                            "/drones/cf1/pose,/drones/cf2/state", "3", "30"], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        out = json.loads(r.stdout)

        async def refused():
            with pytest.raises(websockets.exceptions.InvalidStatus):
                async with websockets.connect(live.url, subprotocols=["something.else"], open_timeout=5):
                    pass
            return True

        assert run_in_thread(refused())
        assert live.front.connections["foxglove.websocket.v1"] >= 1
    finally:
        live.close()
        bus.close()
    assert out["subprotocol"] == "foxglove.websocket.v1" and out["server"] == "groundstation"
    assert out["channels"]["/drones/cf1/pose"]["schemaName"] == "foxglove.PoseInFrame"
    assert out["channels"]["/drones/cf2/state"]["schemaName"] == "gs.DroneState"
    assert [p["pose"]["position"]["x"] for p in out["received"]["/drones/cf1/pose"]][:3] == pytest.approx([0.5] * 3)
    assert all(s["name"] == "cf2" for s in out["received"]["/drones/cf2/state"])
