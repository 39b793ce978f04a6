"""Console and live telemetry figures (make bench): browser update rate, estop latency, translator cost.

1. Against the real sim station (4 drones, 100 Hz, real time) with 3 WebSocket clients of the
   console: each client gets every drone's pose and state at <= 20 Hz (target 15..21 Hz) while
   the station publishes 1200 messages/s; bytes per client per second are printed.
2. Emergency stop round trip through the console (browser protocol -> console -> bus -> station
   tick -> reply) against the baseline, the CLI's own `Bus.request` in the same process:
   target p50 overhead < 20 ms and p99 < 2 control ticks + 20 ms.
3. `foxglove_schemas.translate` of a pose against a json.dumps baseline of the same messages:
   target < 0.8 x the baseline (and < 300 us per pose on this loaded machine).
"""
from __future__ import annotations

import json
import statistics
import textwrap
import threading
import time

import numpy as np
import pytest
from websockets.sync.client import connect

from groundstation.app.config import BusSection, load_config
from groundstation.bus import messages as m
from groundstation.bus.session import Bus
from groundstation.console import start_console
from groundstation.interop.foxglove_schemas import POSE_IN_FRAME, stamp, translate
from tests.conftest import free_port

pytestmark = pytest.mark.benchmark

CONFIG = """
[station]
rate = 100.0
[arena]
size = [4.0, 4.0]
resolution = 0.1
[[drone]]
name = "cf1"
start = [0.5, 0.5, 0.0]
[[drone]]
name = "cf2"
start = [3.5, 0.5, 0.0]
[[drone]]
name = "cf3"
start = [3.5, 3.5, 0.0]
[[drone]]
name = "cf4"
start = [0.5, 3.5, 0.0]
[mocap]
kind = "sim"
[recording]
enabled = false
[mission]
event_count = 0
"""


@pytest.fixture
def running_station(tmp_path):
    from groundstation.app.station import Station

    p = tmp_path / "bench.toml"
    p.write_text(textwrap.dedent(CONFIG))
    ep = f"tcp/127.0.0.1:{free_port()}"
    st = Station(load_config(p), str(p), listen=[ep], record=False, realtime=True)
    st.endpoint = ep
    st.start()
    stop = threading.Event()
    th = threading.Thread(target=lambda: st.run(lambda f: stop.is_set()), daemon=True)
    th.start()
    yield st
    stop.set()
    th.join(timeout=10)
    st.shutdown(land_timeout=1.0)


def _client_rates(url: str, seconds: float, out: dict) -> None:
    counts: dict[str, int] = {}
    nbytes = 0
    with connect(url, open_timeout=5, max_size=None) as ws:
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            raw = ws.recv(timeout=5)
            nbytes += len(raw)
            data = json.loads(raw)
            if isinstance(data, list):
                for item in data:
                    counts[item["k"]] = counts.get(item["k"], 0) + 1
        out["rates"] = {k: v / seconds for k, v in counts.items()}
        out["bytes_per_s"] = nbytes / seconds


def test_bench_console_update_rate_and_estop_latency(running_station):
    st = running_station
    bus = Bus(BusSection(listen=[], connect=[st.endpoint], prefix="gs"), listen=[])
    server = start_console(bus)
    ws_url = server.url.replace("http", "ws") + "ws"
    try:
        time.sleep(1.0)
        results = [dict() for _ in range(3)]
        threads = [threading.Thread(target=_client_rates, args=(ws_url, 5.0, r)) for r in results]
        published0 = st.outbox.count
        t0 = time.monotonic()
        for th in threads:
            th.start()
        for th in threads:
            th.join(timeout=20)
        pub_rate = (st.outbox.count - published0) / (time.monotonic() - t0)
        pose_rates = [r["rates"].get(f"gs/drone/{n}/{k}", 0.0) for r in results for n in st.fleet.names for k in ("pose", "state")]
        print(f"\nstation publishes {pub_rate:.0f} msg/s; per client per drone pose/state: "
              f"min {min(pose_rates):.1f} Hz, median {statistics.median(pose_rates):.1f} Hz, max {max(pose_rates):.1f} Hz; "
              f"{statistics.median(r['bytes_per_s'] for r in results) / 1e3:.1f} kB/s per client")
        assert pub_rate > 800
        assert 15.0 <= min(pose_rates) and max(pose_rates) <= 21.0

        def via_bus() -> float:
            t = time.perf_counter()
            r = bus.request(bus.keys.fleet_cmd, m.Command(action="estop"), timeout=3)
            assert r.ok
            return time.perf_counter() - t

        with connect(ws_url, open_timeout=5, max_size=None) as ws:
            def via_console(k: int) -> float:
                t = time.perf_counter()
                ws.send(json.dumps({"id": k, "op": "cmd", "target": "fleet", "command": {"action": "estop"}}))
                while True:
                    d = json.loads(ws.recv(timeout=5))
                    if isinstance(d, dict) and d.get("reply") == k:
                        assert d["ok"], d
                        return time.perf_counter() - t

            direct, console = [], []
            for k in range(40):  # interleaved so both see the same machine load
                direct.append(via_bus())
                console.append(via_console(k))
        d50, d99 = np.percentile(direct, [50, 99]) * 1e3
        c50, c99 = np.percentile(console, [50, 99]) * 1e3
        print(f"estop round trip: CLI Bus.request p50 {d50:.1f} ms p99 {d99:.1f} ms; "
              f"console p50 {c50:.1f} ms p99 {c99:.1f} ms (overhead p50 {c50 - d50:.1f} ms)")
        assert c50 - d50 < 20.0
        assert c99 < 2 * 10.0 + 20.0 + d99
    finally:
        server.close()
        bus.close()


def test_bench_translate_pose_vs_json_dumps_baseline():
    payload = m.encode(m.DronePose(t=12.34, name="cf1", position=[1.234, 2.345, 0.5], velocity=[0.1, 0.0, 0.0],
                                   yaw=0.3, quaternion=[0.0, 0.0, 0.149438, 0.988771]))

    def baseline(key: str, data: bytes):  # the same two messages built as dicts and json.dumps'ed
        d = json.loads(data)
        x, y, z = d["position"]
        qx, qy, qz, qw = d["quaternion"]
        ts = stamp(d["t"])
        pose = {"position": {"x": x, "y": y, "z": z}, "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}
        return [("/drones/cf1/pose", "foxglove.PoseInFrame", POSE_IN_FRAME,
                 json.dumps({"timestamp": ts, "frame_id": "world", "pose": pose}).encode()),
                ("/tf", "foxglove.FrameTransform", None, json.dumps({
                    "timestamp": ts, "parent_frame_id": "world", "child_frame_id": "cf1",
                    "translation": pose["position"], "rotation": pose["orientation"]}).encode())]

    assert json.loads(translate("gs/drone/cf1/pose", payload)[0][3]) == json.loads(baseline("", payload)[0][3])
    n = 20_000
    ours, base = [], []
    for _ in range(5):
        t = time.perf_counter()
        for _ in range(n):
            translate("gs/drone/cf1/pose", payload)
        ours.append((time.perf_counter() - t) / n)
        t = time.perf_counter()
        for _ in range(n):
            baseline("gs/drone/cf1/pose", payload)
        base.append((time.perf_counter() - t) / n)
    o, b = statistics.median(ours) * 1e6, statistics.median(base) * 1e6
    print(f"\ntranslate(pose): {o:.1f} us (json.dumps baseline {b:.1f} us) -> {1e6 / o:.0f} poses/s on one core")
    assert o < 0.8 * b and o < 300.0  # absolute bound loose: 2 shared cores, load ~8 while measured
