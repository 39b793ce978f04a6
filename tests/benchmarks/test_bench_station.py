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

from groundstation.config import load_config
from groundstation.station import Station
from groundstation.statemachine import State
from tests.conftest import free_port

DURATION = float(os.environ.get("BENCH_STATION_SECONDS", "60"))


def fleet_config(tmp_path: Path, n: int, port: int) -> Path:
    lines = ["[station]\nrate = 100.0\nclock = \"realtime\"\n", "[arena]\nsize = [20.0, 20.0]\nresolution = 0.1\n",
             f"[bus]\nlisten = [\"tcp/127.0.0.1:{port}\"]\n", f"[recording]\nfolder = \"{tmp_path}\"\n"]
    side = int(np.ceil(np.sqrt(n)))
    for k in range(n):
        x, y = 1.0 + 2.0 * (k % side), 1.0 + 2.0 * (k // side)
        lines.append(f"[[drone]]\nname = \"cf{k}\"\nstart = [{x}, {y}, 0.0]\n")
    p = tmp_path / "fleet50.toml"
    p.write_text("\n".join(lines))
    return p


@pytest.mark.benchmark
def test_station_50_drones_100hz(tmp_path):
    port = free_port()
    cfg = load_config(fleet_config(tmp_path, 50, port))
    station = Station(cfg, "fleet50", realtime=True)
    sent = {"pose": 0, "state": 0, "setpoint": 0}

    def count(key: str, payload: bytes) -> None:
        topic = key.rsplit("/", 1)[-1]
        if topic in sent:
            sent[topic] += 1

    out = tmp_path / "listener.json"
    listener = subprocess.Popen([sys.executable, str(Path(__file__).with_name("bus_listener.py")),
                                 f"tcp/127.0.0.1:{port}", cfg.bus.prefix, str(out), str(DURATION + 12)],
                                stdout=subprocess.PIPE, text=True)
    try:
        station.start()
        assert listener.stdout.readline().strip() == "ready"
        time.sleep(2.0)  # let the listener's session connect and declare its subscriber
        f = station.fleet
        for i in range(len(f.names)):
            f.takeoff(i)
        station.outbox.taps.append(count)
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
    p99 = float(np.percentile(ticks, 99) * 1e3)
    print(f"\nstation 50 drones @100 Hz for {DURATION:.0f} s: ticks {len(ticks)}, tick p50 "
          f"{np.median(ticks) * 1e3:.2f} ms p99 {p99:.2f} ms max {ticks.max() * 1e3:.2f} ms, missed deadlines {missed}; "
          f"published {sent}, received {got['counts']}, latency p50 {got['p50_ms']:.3f} ms p99 {got['p99_ms']:.3f} ms "
          f"max {got['max_ms']:.2f} ms; airborne {airborne}/50")
    assert airborne == 50
    assert p99 < 5.0
    assert missed == 0
    assert all(got["counts"][k] >= sent[k] for k in sent)  # the listener was subscribed before counting began
    assert got["p99_ms"] < 2.0
