"""The telemetry process of a wall-paced station: its telemetry reaches outside subscribers and the
recording; when it dies the station says so and publishes from the loop, and the fleet flies on."""
from __future__ import annotations

import os
import pickle
import signal
import time

import numpy as np
import pytest

from groundstation.app.config import BusSection, load_config
from groundstation.app.station import Station
from groundstation.app.telemetry_process import TELEMETRY_NICE, mirror_endpoints
from groundstation.bus import messages as m
from groundstation.bus.session import Bus
from groundstation.loop.statemachine import State
from groundstation.recording.reader import read_messages, summarize
from tests.core.test_recording import KILL_CONFIG

CONFIG = KILL_CONFIG.replace("[station]\n", "[station]\nclock = \"realtime\"\n")  # 2 drones, recording on


def test_mirrored_endpoints_reach_the_station_on_loopback_and_listen_on_any_port():
    connect, listen = mirror_endpoints(["tcp/0.0.0.0:7447", "tcp/192.0.2.1:7448", "tcp/[::]:7449", "tcp/127.0.0.1:0"])
    assert connect == ["tcp/127.0.0.1:7447", "tcp/192.0.2.1:7448", "tcp/[::1]:7449"]
    assert listen == ["tcp/0.0.0.0:0", "tcp/192.0.2.1:0", "tcp/[::]:0", "tcp/127.0.0.1:0"]


def station(tmp_path, port) -> Station:
    p = tmp_path / "s.toml"
    p.write_text(CONFIG.format(port=port, folder=tmp_path / "rec"))
    st = Station(load_config(p), str(p), realtime=True)
    assert st.telemetry_process is not None and st.telemetry_process.dead is None
    return st


def watch_fleet_telemetry(port: int) -> tuple[Bus, list[float]]:
    """An outside session on the station's endpoint noting the time of every FleetTelemetry it gets."""
    heard: list[float] = []
    watcher = Bus(BusSection(listen=[], connect=[f"tcp/127.0.0.1:{port}"]), listen=[])
    watcher.subscribe("gs/fleet/telemetry", lambda k, p: heard.append(m.decode(m.FleetTelemetry, p).t))
    return watcher, heard


@pytest.mark.timeout(90)
def test_an_outside_subscriber_and_the_recording_get_every_tick_from_the_process(tmp_path, port):
    st = station(tmp_path, port)
    watcher, heard = watch_fleet_telemetry(port)
    try:
        pid = st.telemetry_process.proc.pid  # a background worker: it yields a shared core to the loop
        assert os.getpriority(os.PRIO_PROCESS, pid) >= min(os.getpriority(os.PRIO_PROCESS, 0) + TELEMETRY_NICE, 19)
        st.start()
        time.sleep(1.0)  # the watcher links to the telemetry process (gossip)
        f = st.fleet
        f.takeoff(0)
        t0 = st.clock.now()
        first = len(heard)
        st.run(lambda fl: st.clock.now() - t0 >= 2.0)
        sent = st.telemetry_process.counts()["topics"]
        time.sleep(0.3)
        assert first > 0 and len(heard) - first >= 195  # 2 s at 100 Hz, nothing lost on the way
        assert np.all(np.diff(heard) >= 0)  # in order
        assert f.states[0] in (State.HOVERING, State.TAKING_OFF)
    finally:
        st.shutdown()
        watcher.close()
    s = summarize(st.recording)
    final = st.telemetry_process.stats["topics"]  # everything it published until the station closed
    assert sent["telemetry"] > 200 and not s.truncated and s.counts["gs/fleet/telemetry"] == final["telemetry"]
    assert s.counts["gs/drone/cf1/state"] == final["state"] // 2 and "gs/alerts" in s.counts  # the station's own too


@pytest.mark.timeout(90)
def test_a_dead_telemetry_process_is_reported_and_the_loop_publishes_itself(tmp_path, port):
    st = station(tmp_path, port)
    watcher, heard = watch_fleet_telemetry(port)
    try:
        st.start()
        f = st.fleet
        f.takeoff(0)
        f.takeoff(1)
        t0 = st.clock.now()
        st.run(lambda fl: st.clock.now() - t0 >= 1.0)
        os.kill(st.telemetry_process.proc.pid, signal.SIGKILL)
        st.run(lambda fl: st.clock.now() - t0 >= 3.0)
        kinds = [a.kind for a in f.alerts]
        assert "telemetry_process" in kinds
        alert = next(a for a in f.alerts if a.kind == "telemetry_process")
        assert alert.severity == "critical" and "groundstation recover" in alert.text
        assert st.outbox.recorder is None  # the recording ended with the process
        time.sleep(0.3)
        late = [t for t in heard if t > t0 + 2.0]
        assert len(late) >= 50  # the loop's own publishing took over (~100 in that second on a quiet machine)
        assert all(s == State.HOVERING for s in f.states)  # flying on, under control
    finally:
        st.shutdown()
        watcher.close()
    assert all(s == State.IDLE for s in st.fleet.states)


@pytest.mark.timeout(90)
def test_a_fleet_take_off_reaches_the_process_in_one_frame_and_is_recorded_whole(tmp_path, port):
    """The simulator's thrust-unlock alerts of drones taking off in one tick: one frame to the
    process (each of them a pipe write that woke it cost the loop 100 writes at 100 drones), and
    every one of them recorded and on the bus."""
    st = station(tmp_path, port)
    watcher = Bus(BusSection(listen=[], connect=[f"tcp/127.0.0.1:{port}"]), listen=[])
    heard: list[str] = []
    watcher.subscribe("gs/alerts", lambda k, p: heard.append(m.decode(m.Alert, p).kind))
    proc = st.telemetry_process
    frames: list[tuple[bytes, bytes]] = []
    send = proc._send
    proc._send = lambda kind, body: (frames.append((kind, body)), send(kind, body))[1]
    try:
        st.start()
        time.sleep(0.5)
        f = st.fleet
        f.takeoff(0)
        f.takeoff(1)
        t0 = st.clock.now()
        st.run(lambda fl: st.clock.now() - t0 >= 0.5)
        time.sleep(0.3)
    finally:
        st.shutdown()
        watcher.close()
    own = [(kind, pickle.loads(body)) for kind, body in frames if kind in (b"M", b"B")]
    unlocks = [(kind, msg) for kind, msg in own if b"sim.thrust_unlocked" in pickle.dumps(msg)]
    assert len(unlocks) == 1 and unlocks[0][0] == b"B" and len(unlocks[0][1][1]) == 2  # both in one frame
    assert heard.count("sim.thrust_unlocked") == 2
    recorded = [m.decode(m.Alert, p).kind for _, _, p in read_messages(st.recording, {"gs/alerts"})]
    assert recorded.count("sim.thrust_unlocked") == 2
