"""Station benchmark (issue 2): 50 simulated drones at 100 Hz, everything on the bus and recorded.

Targets: loop tick p99 < 5 ms and no missed deadline over 60 s (real-time pacing); an
outside subscriber process receives every telemetry message with p99 latency < 2 ms.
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
from groundstation.loop.statemachine import State
from tests.conftest import free_port

DURATION = float(os.environ.get("BENCH_STATION_SECONDS", "60"))


def fleet_config(tmp_path: Path, n: int, port: int, priority: str = "normal") -> Path:
    lines = [f"[station]\nrate = 100.0\nclock = \"realtime\"\npriority = \"{priority}\"\n", "[arena]\nsize = [20.0, 20.0]\nresolution = 0.1\n",
             f"[bus]\nlisten = [\"tcp/127.0.0.1:{port}\"]\n", f"[recording]\nfolder = \"{tmp_path}\"\n"]
    side = int(np.ceil(np.sqrt(n)))
    for k in range(n):
        x, y = 1.0 + 2.0 * (k % side), 1.0 + 2.0 * (k // side)
        lines.append(f"[[drone]]\nname = \"cf{k}\"\nstart = [{x}, {y}, 0.0]\n")
    p = tmp_path / "fleet50.toml"
    p.write_text("\n".join(lines))
    return p


def run_station(tmp_path: Path, priority: str) -> dict:
    """Take off 50 drones and hover DURATION s in real time; tick, deadline and listener figures."""
    port = free_port()
    cfg = load_config(fleet_config(tmp_path, 50, port, priority))
    station = Station(cfg, "fleet50", realtime=True)
    sent = {"pose": 0, "state": 0, "setpoint": 0}

    def count(key: str, payload: bytes) -> None:
        topic = key.rsplit("/", 1)[-1]
        if topic in sent:
            sent[topic] += 1

    out = tmp_path / f"listener-{priority}.json"
    listener = subprocess.Popen([sys.executable, str(Path(__file__).with_name("bus_listener.py")),
                                 f"tcp/127.0.0.1:{port}", cfg.bus.prefix, str(out), str(DURATION + 12)],
                                stdout=subprocess.PIPE, text=True)
    rt = []
    try:
        station.start()
        assert listener.stdout.readline().strip() == "ready"
        time.sleep(2.0)  # let the listener's session connect and declare its subscriber
        f = station.fleet
        for i in range(len(f.names)):
            f.takeoff(i)
        station.outbox.taps.append(count)
        f.listeners.append(lambda fl: rt.append(os.sched_getscheduler(0) == os.SCHED_FIFO) if not rt else None)
        t0 = station.clock.now()
        missed0 = station.clock.missed
        f.stats.durations.clear()
        station.run(lambda fl: station.clock.now() - t0 >= DURATION)
        ticks = np.array(f.stats.durations)
        missed = station.clock.missed - missed0
        station.outbox.taps.remove(count)
        airborne = sum(s in (State.HOVERING, State.FLYING, State.TAKING_OFF) for s in f.states)
    finally:
        station.shutdown()
    listener.wait(timeout=DURATION + 60)
    got = json.loads(out.read_text())
    r = {"priority": priority, "fifo": bool(rt and rt[0]), "ticks": len(ticks), "p50": float(np.median(ticks) * 1e3),
         "p99": float(np.percentile(ticks, 99) * 1e3), "max": float(ticks.max() * 1e3), "missed": missed,
         "sent": sent, "got": got, "airborne": airborne}
    print(f"\nstation 50 drones @100 Hz for {DURATION:.0f} s, loop priority {priority} (SCHED_FIFO {r['fifo']}): "
          f"ticks {r['ticks']}, tick p50 {r['p50']:.2f} ms p99 {r['p99']:.2f} ms max {r['max']:.2f} ms, missed "
          f"deadlines {missed}; published {sent}, received {got['counts']}, latency p50 {got['p50_ms']:.3f} ms "
          f"p99 {got['p99_ms']:.3f} ms max {got['max_ms']:.2f} ms; airborne {airborne}/50")
    return r


@pytest.mark.benchmark
def test_station_50_drones_100hz(tmp_path):
    normal = run_station(tmp_path, "normal")  # the default, for comparison: a lost time slice is a missed tick
    r = run_station(tmp_path, "realtime")
    for x in (normal, r):
        assert x["airborne"] == 50
        assert all(x["got"]["counts"][k] >= x["sent"][k] for k in x["sent"])  # subscribed before counting began
    assert r["fifo"], "real-time priority not permitted here (see README: station.priority)"
    assert r["p99"] < 5.0
    assert r["missed"] == 0
    assert r["got"]["p99_ms"] < 2.0
