"""Station benchmarks: simulated drones at 100 Hz in real time, everything on the bus and recorded.

Issue 2 (50 drones): loop tick p99 < 5 ms and no missed deadline over 60 s; an outside subscriber
process receives every telemetry message with p99 latency < 2 ms.
Issue 19: 50 drones at the default (normal) priority with a CPU hog at normal priority keeping
one core busy for 10 min (BENCH_HOG_SECONDS): 0 missed, tick p99 < 2.5 ms, mocap-to-setpoint p99
< 3 ms, every message received, latency p99 < 2 ms; 100 drones on a quiet machine for 5 min
(BENCH_100_SECONDS): 0 missed, tick p99 < 5 ms. Each beside the old path (`[station] telemetry =
"inline"`: encoding, recording and publishing in the loop thread) for a shorter run.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from groundstation.app.config import load_config
from groundstation.app.station import Station
from groundstation.loop.samples import Samples
from groundstation.loop.statemachine import State
from tests.benchmarks.steal import PerSecond
from tests.conftest import free_port

DURATION = float(os.environ.get("BENCH_STATION_SECONDS", "60"))
HOG_DURATION = float(os.environ.get("BENCH_HOG_SECONDS", "600"))
DURATION_100 = float(os.environ.get("BENCH_100_SECONDS", "300"))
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
                telemetry: str = "process", hog: bool = False) -> dict:
    """Take off n drones and hover `duration` s in real time; tick, deadline, mocap-to-setpoint and
    listener figures (the listener is a process of its own, as Foxglove or a plotting script is)."""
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
    return r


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
    r = run_station(tmp_path, hog=True, duration=HOG_DURATION)
    for x in (inline, r):
        assert x["airborne"] == 50 and every_message_received(x)
    assert r["missed"] == 0 and r["p99"] < 2.5 and r["mocap_p99"] < 3.0 and r["got"]["p99_ms"] < 2.0


@pytest.mark.benchmark
@pytest.mark.timeout(3600)
def test_station_100_drones_quiet(tmp_path):
    inline = run_station(tmp_path, n=100, telemetry="inline", duration=min(DURATION_100, 60.0))  # the old path
    r = run_station(tmp_path, n=100, duration=DURATION_100)
    for x in (inline, r):
        assert x["airborne"] == 100 and every_message_received(x)
    assert r["missed"] == 0 and r["p99"] < 5.0
