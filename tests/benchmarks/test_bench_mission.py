"""The mission at real-time pace (issue 14): 10 simulated drones, 100 Hz, the group system on
with events at 1/s needing 1, 2 or 3 UAVs, for BENCH_MISSION_SECONDS (default 300 s).

Targets: 0 missed deadlines, loop tick p99 < 5 ms while the group system decides (its
searches run off the loop thread), and the decision latency (new events handed to the group
system -> its paths sent) p50 / p99 reported. Side by side, the same run with the
decisions made inline in the loop thread (the old path) for its tick figures, and the same
event stream in lockstep (every decision applied in the tick that asked, simulated time):
the paced mission must serve at least 90 % of what lockstep serves (at 1 event/s with these
classes the 10 drones cannot keep up - lockstep serves ~73 % of 300 events, the queue grows -
so the figure says that thinking off the loop thread costs no service, not that all are served).
"""
from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest

from groundstation.app.config import load_config
from groundstation.app.station import Station
from groundstation.loop.samples import Samples
from groundstation.loop.statemachine import State
from tests.benchmarks.steal import PerSecond
from tests.conftest import free_port

DURATION = float(os.environ.get("BENCH_MISSION_SECONDS", "300"))


def mission_config(tmp_path, seconds: float):
    port = free_port()
    lines = ["[station]\nrate = 100.0\nclock = \"realtime\"\nmax_duration = 0\n",
             "[arena]\nsize = [8.0, 8.0]\nresolution = 0.1\n",
             f"[bus]\nlisten = [\"tcp/127.0.0.1:{port}\"]\n", "[recording]\nenabled = false\n",
             f"[mission]\nevent_rate = 1.0\nevent_count = {int(seconds)}\nfirst_event = 2.0\nservice_time = 2.0\n"
             "coverage_restarts = 2\n[mission.dispatch]\nallow_overtake = true\n"
             "[mission.dispatch.separation]\ndistance = 0.6\n",
             "[[mission.events]]\nm = 1\nrate = 0.6\ndensity = \"uniform\"\n",
             "[[mission.events]]\nm = 2\nrate = 0.3\ndensity = \"uniform\"\n",
             "[[mission.events]]\nm = 3\nrate = 0.1\ndensity = \"uniform\"\n"]
    for k in range(10):
        lines.append(f"[[drone]]\nname = \"cf{k + 1}\"\nstart = [{1.0 + 1.5 * (k % 5)}, {1.0 + 5.0 * (k // 5)}, 0.0]\n")
    p = tmp_path / "mission10.toml"
    p.write_text("\n".join(lines))
    return load_config(p)


def start_mission(st: Station, offload: bool):
    """Start the station, take every drone off as the mission, and switch the group system on."""
    st.start()
    f = st.fleet
    group = st.enable_group_system(False, progress=False, offload=offload)
    for i in range(len(f.names)):
        f.takeoff(i, source="mission")
    st.run(lambda fl: all(s == State.HOVERING for s in fl.states), max_time=30)
    group.set_enabled(True)
    return group


def lockstep_served(tmp_path, seconds: float) -> tuple[int, int]:
    """(events handed in, served) of the same mission in lockstep simulated time."""
    cfg = mission_config(tmp_path, seconds)
    cfg = dataclasses.replace(cfg, station=dataclasses.replace(cfg.station, clock="lockstep"))
    st = Station(cfg, "mission10", bus=False, record=False, realtime=False)
    try:
        group = start_mission(st, offload=False)
        t0 = st.clock.now()
        st.run(lambda fl: st.clock.now() - t0 >= seconds)
        events = list(group.events.values())
    finally:
        st.shutdown()
    return len(events), sum(e.status.value == "done" for e in events)


def run_mission(tmp_path, threaded: bool, seconds: float) -> dict:
    cfg = mission_config(tmp_path, seconds)
    st = Station(cfg, "mission10", bus=True, record=False, realtime=True)
    try:
        group = start_mission(st, offload=threaded)
        f = st.fleet
        t0, missed0 = st.clock.now(), st.clock.missed
        f.stats.durations = Samples(int(seconds * 100) + 100)  # every tick of the run
        per_second = PerSecond()
        f.listeners.append(per_second)
        st.run(lambda fl: st.clock.now() - t0 >= seconds)
        ticks = np.array(f.stats.durations) * 1e3
        missed = st.clock.missed - missed0
        lat = np.array(group.decision_latency) * 1e3 if group.decision_latency else np.full(1, np.nan)
        dec = np.array(group.decision_seconds) * 1e3 if group.decision_seconds else np.full(1, np.nan)
        events = list(group.events.values())
    finally:
        st.shutdown()
    r = {"threaded": threaded, "ticks": len(ticks), "p50": float(np.median(ticks)), "p99": float(np.percentile(ticks, 99)),
         "max": float(ticks.max()), "missed": int(missed), "lat_p50": float(np.percentile(lat, 50)),
         "lat_p99": float(np.percentile(lat, 99)), "dec_p50": float(np.percentile(dec, 50)),
         "dec_p99": float(np.percentile(dec, 99)), "events": len(events),
         "done": sum(e.status.value == "done" for e in events), "per_second": per_second.summary()}
    print(f"\nmission 10 drones @100 Hz real time for {seconds:.0f} s, decisions "
          f"{'in their own process' if threaded else 'inline in the loop thread (old path)'}: ticks {r['ticks']}, tick p50 {r['p50']:.2f} ms "
          f"p99 {r['p99']:.2f} ms max {r['max']:.2f} ms, missed {r['missed']}; events handed in {r['events']}, "
          f"served {r['done']}; decision latency (new events -> paths sent) p50 {r['lat_p50']:.1f} ms p99 {r['lat_p99']:.1f} ms; "
          f"decision work p50 {r['dec_p50']:.1f} ms p99 {r['dec_p99']:.1f} ms; {r['per_second']}", flush=True)
    return r


@pytest.mark.benchmark
@pytest.mark.timeout(3600)
def test_bench_mission_10_drones_realtime(tmp_path):
    old = run_mission(tmp_path, threaded=False, seconds=min(DURATION, 60.0))
    new = run_mission(tmp_path, threaded=True, seconds=DURATION)
    handed, served = lockstep_served(tmp_path, DURATION)
    print(f"lockstep, same events: handed in {handed}, served {served}; paced served {new['done']} "
          f"({new['done'] / max(served, 1):.0%} of lockstep)", flush=True)
    assert new["missed"] == 0, new
    assert new["p99"] < 5.0, new
    assert new["done"] >= 0.9 * served, (new, served)
    assert old["ticks"] > 0
