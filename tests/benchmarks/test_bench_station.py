"""Station benchmarks: simulated drones at 100 Hz in real time, everything on the bus and recorded.

Issue 2 (50 drones): loop tick p99 < 5 ms and no missed deadline over 60 s; an outside subscriber
process receives every telemetry message with p99 latency < 2 ms.
Issue 19: 50 drones at the default (normal) priority with a CPU hog at normal priority keeping
one core busy for 10 min (BENCH_HOG_SECONDS): 0 missed, tick p99 < 2.5 ms, mocap-to-setpoint p99
< 3 ms, every message received, latency p99 < 2 ms; 100 drones on a quiet machine for 5 min
(BENCH_100_SECONDS): 0 missed, tick p99 < 5 ms. Each beside the old path (`[station] telemetry =
"inline"`: encoding, recording and publishing in the loop thread) for a shorter run, and beside
zenoh alone putting the same tick's messages every 10 ms to the same subscriber
(BENCH_FLOOR_SECONDS, bus_burst.py): the latency the bus itself costs on this machine.
"""
from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from groundstation.app.config import load_config
from groundstation.app.station import Station
from groundstation.bus.tick_encoder import TickEncoder
from groundstation.loop.samples import Samples
from groundstation.loop.statemachine import State
from groundstation.loop.telemetry import TelemetryPublisher
from tests.benchmarks.steal import PerSecond
from tests.conftest import free_port

DURATION = float(os.environ.get("BENCH_STATION_SECONDS", "60"))
HOG_DURATION = float(os.environ.get("BENCH_HOG_SECONDS", "600"))
DURATION_100 = float(os.environ.get("BENCH_100_SECONDS", "300"))
FLOOR_SECONDS = float(os.environ.get("BENCH_FLOOR_SECONDS", "60"))  # zenoh alone with the same messages
HOG = "import time\nend = time.monotonic() + {s}\nwhile time.monotonic() < end:\n    pass\n"  # one core, bounded


def fleet_config(tmp_path: Path, n: int, port: int, priority: str = "normal", telemetry: str = "process") -> Path:
    lines = [f"[station]\nrate = 100.0\nclock = \"realtime\"\npriority = \"{priority}\"\ntelemetry = \"{telemetry}\"\nmax_duration = 0\n",
             "[arena]\nsize = [24.0, 24.0]\nresolution = 0.1\n",
             f"[bus]\nlisten = [\"tcp/127.0.0.1:{port}\"]\n", f"[recording]\nfolder = \"{tmp_path}\"\n",
             "[sim]\nbattery_capacity_mah = 1000.0\n"]  # a 10-minute hover on one battery (a 250 mAh one lasts ~7)
    side = int(np.ceil(np.sqrt(n)))
    for k in range(n):
        x, y = 1.0 + 2.0 * (k % side), 1.0 + 2.0 * (k // side)
        lines.append(f"[[drone]]\nname = \"cf{k}\"\nstart = [{x}, {y}, 0.0]\n")
    p = tmp_path / f"fleet{n}.toml"
    p.write_text("\n".join(lines))
    return p


def run_station(tmp_path: Path, priority: str = "normal", n: int = 50, duration: float = DURATION,
                telemetry: str = "process", hog: bool = False, floor: float = 0.0) -> dict:
    """Take off n drones and hover `duration` s in real time; tick, deadline, mocap-to-setpoint and
    listener figures (the listener is a process of its own, as Foxglove or a plotting script is);
    with `floor` s, then zenoh's own latency for the same messages (`zenoh_floor`)."""
    port = free_port()
    cfg = load_config(fleet_config(tmp_path, n, port, priority, telemetry))
    station = Station(cfg, f"fleet{n}", realtime=True)
    out = tmp_path / f"listener-{priority}-{telemetry}-{n}.json"
    listener = subprocess.Popen([sys.executable, str(Path(__file__).with_name("bus_listener.py")),
                                 f"tcp/127.0.0.1:{port}", cfg.bus.prefix, str(out), str(duration + 12)],
                                stdout=subprocess.PIPE, text=True)
    rt: list[bool] = []
    hogger = None
    sent: dict[str, int] = {}
    lag = 0.0
    try:
        station.start()
        assert listener.stdout is not None and listener.stdout.readline().strip() == "ready"
        time.sleep(2.0)  # let the listener's session connect and declare its subscriber
        f = station.fleet
        for i in range(len(f.names)):
            f.takeoff(i)
        proc = station.telemetry_process
        assert (proc is not None) == (telemetry == "process")
        counted: dict[str, int] = {}

        def count(key: str, payload: bytes) -> None:
            topic = key.rsplit("/", 1)[-1]
            counted[topic] = counted.get(topic, 0) + 1

        before = proc.counts(timeout=600)["topics"] if proc is not None else {}
        if proc is None:
            station.outbox.taps.append(count)
        if hog:
            hogger = subprocess.Popen([sys.executable, "-c", HOG.format(s=duration + 5)])
        f.listeners.append(lambda fl: rt.append(os.sched_getscheduler(0) == os.SCHED_FIFO) if not rt else None)
        t0 = station.clock.now()
        missed0 = station.clock.missed
        f.stats.durations = Samples(int(duration * 100) + 100)
        f.stats.mocap_latency = Samples(int(duration * 100) + 100)
        per_second = PerSecond()
        f.listeners.append(per_second)
        station.run(lambda fl: station.clock.now() - t0 >= duration)
        ticks = np.array(f.stats.durations)
        lat = np.array(f.stats.mocap_latency)
        missed = station.clock.missed - missed0
        if proc is not None:
            lag = time.monotonic()
            after = proc.counts(timeout=600)["topics"]  # waits for what the process still has queued
            lag = time.monotonic() - lag
            sent = {k: after.get(k, 0) - before.get(k, 0) for k in ("pose", "state", "setpoint", "telemetry")}
        else:
            station.outbox.taps.remove(count)
            sent = {k: counted.get(k, 0) for k in ("pose", "state", "setpoint", "telemetry")}
        airborne = sum(s in (State.HOVERING, State.FLYING, State.TAKING_OFF) for s in f.states)
        tick = one_tick_messages(station) if floor else None
    finally:
        if hogger is not None:
            hogger.kill()
        station.shutdown()
    listener.wait(timeout=duration + 60)
    got = json.loads(out.read_text())
    r = {"priority": priority, "telemetry": telemetry, "n": n, "hog": hog, "fifo": bool(rt and rt[0]),
         "ticks": len(ticks), "p50": float(np.median(ticks) * 1e3), "p99": float(np.percentile(ticks, 99) * 1e3),
         "max": float(ticks.max() * 1e3), "missed": missed, "mocap_p50": float(np.median(lat) * 1e3),
         "mocap_p99": float(np.percentile(lat, 99) * 1e3), "sent": sent, "got": got, "airborne": airborne,
         "lag": lag, "alerts": sorted({a.kind for a in station.fleet.alerts}), "per_second": per_second.summary()}
    print(f"\nstation {n} drones @100 Hz for {duration:.0f} s, priority {priority} (SCHED_FIFO {r['fifo']}), telemetry "
          f"{telemetry}{', CPU hog' if hog else ''}: ticks {r['ticks']}, tick p50 {r['p50']:.2f} ms p99 {r['p99']:.2f} ms "
          f"max {r['max']:.2f} ms, missed {missed}; mocap->setpoint p50 {r['mocap_p50']:.2f} ms p99 {r['mocap_p99']:.2f} ms;"
          f" published {sent}, received {got['counts']}, latency p50 {got['p50_ms']:.3f} ms p99 {got['p99_ms']:.3f} ms "
          f"max {got['max_ms']:.2f} ms (p99 by topic {got['p99_by_topic_ms']}); airborne {airborne}/{n}; telemetry process behind at the end by {lag:.1f} s; "
          f"alert kinds {r['alerts']}; {r['per_second']}")
    r["floor"] = zenoh_floor(tmp_path, tick, floor, hog) if tick is not None else None
    return r


def one_tick_messages(station: Station) -> tuple[list[str], list[bytes]]:
    """The keys and payloads of one more tick of the running station, encoded as its telemetry
    process encodes them (the same encoder and publisher), in the order it puts them."""
    f = station.fleet
    snaps: list = []
    out, f.telemetry_out = f.telemetry_out, SimpleNamespace(submit=snaps.append)
    try:
        station.run(lambda fl: len(snaps) >= 1)
    finally:
        f.telemetry_out = out
    got: list[tuple[list[str], list[bytes]]] = []
    enc = TickEncoder(f.names, [d.uri for d in station.cfg.drones], f.bodies)
    TelemetryPublisher(enc, lambda k, p: got.append((list(k), list(p))), f.keys.fleet_telemetry, f.pose_keys,
                       f.state_keys, f.setpoint_keys).submit(snaps[0])
    return got[0]


def zenoh_floor(tmp_path: Path, tick: tuple[list[str], list[bytes]], seconds: float, hog: bool) -> dict:
    """The same subscriber's latency for the same messages put by a bare zenoh session every 10 ms
    (bus_burst.py): what the bus alone costs on this machine (the floor under the station's figure)."""
    port = free_port()
    tick_file = tmp_path / "tick.pickle"
    tick_file.write_bytes(pickle.dumps(tick))
    out = tmp_path / "floor.json"
    here = Path(__file__).parent
    pub = subprocess.Popen([sys.executable, str(here / "bus_burst.py"), str(port), str(tick_file), str(seconds)],
                           stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    hogger = listener = None
    try:
        assert pub.stdout is not None and pub.stdin is not None and pub.stdout.readline().strip() == "ready"
        listener = subprocess.Popen([sys.executable, str(here / "bus_listener.py"), f"tcp/127.0.0.1:{port}",
                                     tick[0][0].removesuffix("/fleet/telemetry"), str(out), str(seconds + 4.0)],
                                    stdout=subprocess.PIPE, text=True)
        assert listener.stdout is not None and listener.stdout.readline().strip() == "ready"
        time.sleep(2.0)  # the subscriber links and declares
        if hog:
            hogger = subprocess.Popen([sys.executable, "-c", HOG.format(s=seconds + 2)])
        pub.stdin.write("go\n")
        pub.stdin.flush()
        sent = int(pub.stdout.readline().split()[1])
        pub.wait(timeout=30)
        listener.wait(timeout=seconds + 60)
    finally:
        for p in (hogger, pub, listener):
            if p is not None and p.poll() is None:
                p.kill()
    got = json.loads(out.read_text())
    per_tick = {t: sum(k.endswith(t) for k in tick[0]) for t in ("pose", "state", "setpoint", "telemetry")}
    got["all_received"] = all(got["counts"][t] >= sent * c for t, c in per_tick.items())
    print(f"zenoh alone, the same {len(tick[0])} messages every 10 ms for {seconds:.0f} s{', CPU hog' if hog else ''}: "
          f"latency p50 {got['p50_ms']:.3f} ms p99 {got['p99_ms']:.3f} ms max {got['max_ms']:.2f} ms "
          f"(p99 by topic {got['p99_by_topic_ms']}); all received {got['all_received']}")
    return got


def every_message_received(r: dict) -> bool:
    return all(r["got"]["counts"][k] >= r["sent"][k] > 0 for k in r["sent"])  # subscribed before counting began


@pytest.mark.benchmark
@pytest.mark.timeout(900)
def test_station_50_drones_100hz(tmp_path):
    inline = run_station(tmp_path, "normal", telemetry="inline", duration=min(DURATION, 30.0))  # the old path
    normal = run_station(tmp_path, "normal")  # the default
    r = run_station(tmp_path, "realtime")
    for x in (inline, normal, r):
        assert x["airborne"] == 50 and every_message_received(x)
    assert r["fifo"], "real-time priority not permitted here (see README: station.priority)"
    assert normal["p99"] < 5.0 and normal["missed"] == 0 and normal["got"]["p99_ms"] < 2.0


@pytest.mark.benchmark
@pytest.mark.timeout(3600)
def test_station_50_drones_with_a_cpu_hog(tmp_path):
    inline = run_station(tmp_path, telemetry="inline", hog=True, duration=min(HOG_DURATION, 60.0))  # the old path
    r = run_station(tmp_path, hog=True, duration=HOG_DURATION, floor=FLOOR_SECONDS)
    for x in (inline, r):
        assert x["airborne"] == 50 and every_message_received(x)
    assert r["missed"] == 0 and r["p99"] < 2.5 and r["mocap_p99"] < 3.0 and r["got"]["p99_ms"] < 2.0


@pytest.mark.benchmark
@pytest.mark.timeout(3600)
def test_station_100_drones_quiet(tmp_path):
    inline = run_station(tmp_path, n=100, telemetry="inline", duration=min(DURATION_100, 60.0))  # the old path
    r = run_station(tmp_path, n=100, duration=DURATION_100, floor=FLOOR_SECONDS)
    for x in (inline, r):
        assert x["airborne"] == 100 and every_message_received(x)
    assert r["missed"] == 0 and r["p99"] < 5.0
