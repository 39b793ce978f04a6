"""CPU of the telemetry process per 50-drone tick: decode, encode, record (with the Foxglove view), publish.

Drives the product's own per-snapshot path in one process: `telemetry_process._Worker` (the
process's `TelemetryPublisher`, `TickEncoder`, `McapRecorder` with the Foxglove view, its own
Zenoh session connected to a station session, as `python -m groundstation.app.telemetry_process`
runs them) gets each tick's `TickSnapshot` in its wire form, exactly as from the station's pipe.
50 drones hovering (mocap noise, a hover thrust, every drone with a fix), every tick's per-drone
messages, recording to a temp dir. The figure is the process's CPU time per tick (every thread:
the handling thread, the recorder's writer thread, Zenoh's threads), measured in a child process
per round. No subscriber: Zenoh's puts cost what they cost with no one listening.

Side by side: BENCH_TELEMETRY_BASELINE=<git revision> extracts that revision's `groundstation/`
(`git archive`, the repository untouched) and measures it in the same rounds, interleaved with
the working tree's. BENCH_TELEMETRY_PROFILE=1 prints each side's cProfile (by own time).

Before and after, measured side by side with this benchmark (BENCH_TELEMETRY_BASELINE=HEAD at
7fa34b2, the code this work started from) on the 2-core machine while other jobs kept it busy (load
average 2-8; both sides inflate with the load), process CPU per 50-drone tick, median of the rounds:

    5 x 1000 ticks, load ~6:   before 4.81 ms   now 3.08 ms  (handling thread p50 4.59 -> 2.74 ms)
    3 x 600 ticks, load ~2.5:  before 5.13 ms   now 2.87 ms
    3 x 600 ticks, load ~2.4:  before 5.44 ms   now 3.22 ms  (zstd still at level 3)

Where the time went before (thread CPU by phase, 4.9 ms at load ~5): encoding 46 % (151 dicts,
~2,600 Python floats, 151 orjson calls), the recorder 32 % (its Foxglove view parsed the 15 kB
fleet message every tick to draw nothing; zstd level 3; per-message key lookups), Zenoh's 151 puts
13 %, a Python call per message counting topics 6 %, decoding the snapshot 3.5 %. The target is <= 2 ms (asserted) on a quiet machine.
"""
from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DRONES = int(os.environ.get("BENCH_TELEMETRY_DRONES", "50"))
TICKS = int(os.environ.get("BENCH_TELEMETRY_TICKS", "1000"))
ROUNDS = int(os.environ.get("BENCH_TELEMETRY_ROUNDS", "5"))
TARGET_MS = 2.0


def _child(n: int, ticks: int, profile: bool) -> dict:
    """One measurement, in this (child) process: whatever `groundstation` is first on sys.path."""
    import pickle
    import socket
    import time

    import numpy as np

    from groundstation.app import telemetry_process as tp
    from groundstation.bus.config import BusSection
    from groundstation.bus.keys import Keys
    from groundstation.bus.session import Bus
    from groundstation.bus.tick_encoder import SETPOINT_KINDS
    from groundstation.loop.statemachine import CODES, State
    from groundstation.loop.telemetry import TickSnapshot

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    station = Bus(BusSection(listen=[f"tcp/127.0.0.1:{port}"]))
    names = [f"cf{i + 1}" for i in range(n)]
    k = Keys("gs")
    keys = {"fleet": k.fleet_telemetry, "pose": [k.pose(x) for x in names], "state": [k.state(x) for x in names],
            "setpoint": [k.setpoint(x) for x in names]}
    tick_keys = [keys["fleet"]] + keys["pose"] + keys["state"] + keys["setpoint"]
    epoch_ns = time.time_ns() - 10 ** 10
    init = {"bus": BusSection(listen=[f"tcp/127.0.0.1:{port}"]), "tick_keys": tick_keys, "station_zid": station.origin,
            "epoch_ns": epoch_ns, "names": names, "uris": [f"radio://0/80/2M/E7E7E7E7{i:02X}" for i in range(n)],
            "bodies": names, "prefix": "gs", "every": 1, "keys": keys}

    rng = np.random.default_rng(1)
    home = np.column_stack([np.arange(n) % 10 * 0.5, np.arange(n) // 10 * 0.5, np.ones(n)])
    frames = []
    for j in range(ticks + 100):  # hovering: mocap noise around the targets, a hover thrust
        yaw = rng.normal(0, 0.01, n)
        frames.append(TickSnapshot(
            t=10.0 + j * 0.01, valid=np.ones(n, bool), position=home + rng.normal(0, 0.003, (n, 3)),
            velocity=rng.normal(0, 0.02, (n, 3)), yaw=yaw,
            quaternion=np.column_stack([np.zeros((n, 2)), np.sin(yaw / 2), np.cos(yaw / 2)]),
            pose_age=rng.uniform(0.004, 0.012, n), states=np.full(n, CODES[State.HOVERING], np.int8),
            onboard=["flying"] * n, battery_v=3.9 + rng.normal(0, 0.01, n), link_quality=np.ones(n),
            connected=np.ones(n, bool), target=home.copy(), cross_track_error=rng.uniform(0, 0.01, n),
            tasks=[""] * n, kinds=np.full(n, SETPOINT_KINDS.index("attitude"), np.int8),
            attitude=np.column_stack([rng.normal(0, 0.01, (n, 3)), 0.265 + rng.normal(0, 0.002, n)]),
            velocity_setpoint=np.zeros((n, 3))).to_bytes())
    out: dict = {}
    with tempfile.TemporaryDirectory() as d:
        worker = tp._Worker(init, os.open(os.devnull, os.O_WRONLY))
        worker.handle(ord("C"), pickle.dumps(("record", str(Path(d) / "run.mcap"), 0.5, epoch_ns / 1e9,
                                              tick_keys + [k.alerts, k.clock, k.coverage])))
        for f in frames[:100]:
            worker.handle(ord("T"), f)
        prof = None
        if profile:
            import cProfile

            prof = cProfile.Profile(time.thread_time)
            prof.enable()
        per = []
        cpu0, wall0 = time.process_time(), time.perf_counter()
        for f in frames[100:]:
            a = time.thread_time()
            worker.handle(ord("T"), f)
            per.append(time.thread_time() - a)
        worker.recorder.flush()  # the writer thread's work for these ticks
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        if prof is not None:
            import io
            import pstats

            prof.disable()
            text = io.StringIO()
            pstats.Stats(prof, stream=text).sort_stats("tottime").print_stats(15)
            out["profile"] = text.getvalue()
        worker.finish()
        out.update(cpu_ms=cpu / ticks * 1e3, thread_p50_ms=float(np.median(per)) * 1e3, wall_ms=wall / ticks * 1e3,
                   messages=worker.publisher.messages, topics=worker.stats()["topics"])
    station.close()
    return out


def measure(tree: Path, n: int, ticks: int, profile: bool = False) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    run = subprocess.run([sys.executable, __file__, "--child", str(n), str(ticks), "1" if profile else "0"],
                         env=env, cwd=tree, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


def baseline_tree(rev: str, into: Path) -> Path:
    """`rev`'s groundstation package, extracted beside nothing else (read-only for the repository)."""
    archive = subprocess.run(["git", "archive", rev, "groundstation"], cwd=ROOT, capture_output=True, check=True)
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive.stdout, check=True)
    return into


@pytest.mark.benchmark
@pytest.mark.timeout(3600)
def test_telemetry_process_cpu_per_50_drone_tick(tmp_path):
    rev = os.environ.get("BENCH_TELEMETRY_BASELINE")
    profile = os.environ.get("BENCH_TELEMETRY_PROFILE") == "1"
    sides = {"now": ROOT}
    if rev:
        sides[f"before ({rev})"] = baseline_tree(rev, tmp_path)
    results: dict[str, list[dict]] = {name: [] for name in sides}
    for _ in range(ROUNDS):
        for name, tree in sides.items():
            results[name].append(measure(tree, DRONES, TICKS))
    if profile:
        for name, tree in sides.items():
            print(f"\n---- {name}: profile (thread CPU), {TICKS} ticks ----")
            print(measure(tree, DRONES, TICKS, profile=True)["profile"])
    print(f"\ntelemetry process, {DRONES} drones, {TICKS} ticks x {ROUNDS} rounds (process CPU per tick, all threads):")
    medians = {}
    for name, rs in results.items():
        cpu = [r["cpu_ms"] for r in rs]
        medians[name] = statistics.median(cpu)
        print(f"  {name:24s} median {medians[name]:.3f} ms (rounds {', '.join(f'{c:.3f}' for c in cpu)}), "
              f"handling thread p50 {statistics.median(r['thread_p50_ms'] for r in rs):.3f} ms, "
              f"wall {statistics.median(r['wall_ms'] for r in rs):.3f} ms")
    now = results["now"][0]
    assert now["messages"] == (1 + 3 * DRONES) * (TICKS + 100)
    assert now["topics"] == {"telemetry": TICKS + 100, "pose": DRONES * (TICKS + 100), "state": DRONES * (TICKS + 100),
                             "setpoint": DRONES * (TICKS + 100)}
    if DRONES == 50:
        assert medians["now"] <= TARGET_MS, f"{medians['now']:.3f} ms per tick (target {TARGET_MS} ms)"


if __name__ == "__main__" and sys.argv[1:2] == ["--child"]:
    print(json.dumps(_child(int(sys.argv[2]), int(sys.argv[3]), sys.argv[4] == "1")))
