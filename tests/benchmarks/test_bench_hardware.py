"""Hardware-path benchmark: 10 drones x 100 Hz setpoints + extpose over CRTP/UDP links.

The sims run in their own process (as `groundstation sitl` does). Target: they receive >= 95 % of 1000 setpoints/s and 1000 poses/s
through unmodified cflib and CrazyflieDriver, and the caller's send calls stay
non-blocking (median < 0.1 ms per drone per tick; p99 printed, it is scheduling noise). Baseline side by side: the same datagrams
from raw sockets (no cflib), and packed poses through the simulated radio's broadcast
port (half the pose packets on the air for the same poses received).
"""
from __future__ import annotations

import resource
import socket
import struct
import time

import numpy as np
import pytest

from drivers.base import Pose
from drivers.crazyflie import CrazyflieDriver
from drivers.radio import PoseBroadcaster, RadioConfig, UdpBroadcast
from sim.config import SimConfig
from sim.crtp import CrtpServer, free_udp_ports
from sim.crtp.sitl import grid_starts
from sim.world import SimWorld

pytestmark = [pytest.mark.benchmark, pytest.mark.timeout(300)]
N, RATE, SECONDS = 10, 100.0, 5.0


def _server(broadcast: bool = False):
    world = SimWorld([f"cf{k}" for k in range(N)], grid_starts(N), SimConfig(seed=1))
    world.advance(world.dt)
    return world, CrtpServer(world, free_udp_ports(N), broadcast_port=0 if broadcast else None).start()


def _serve(conn, broadcast: bool) -> None:
    """Child process: the simulated Crazyflies, as `groundstation sitl` runs them (own GIL)."""
    world, server = _server(broadcast)
    conn.send((server.uris, server.broadcast_uri, [fw.address_id for fw in server.firmware]))
    while True:
        msg = conn.recv()
        if msg == "counts":
            with server.lock:
                conn.send(server.counts())
        else:
            server.stop()
            conn.send("bye")
            return


class SimProcess:
    """The CRTP sims in a separate process; `counts()` asks it what it has received."""

    def __init__(self, broadcast: bool = False) -> None:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, broadcast), daemon=True)
        self._proc.start()
        if not self._conn.poll(60):
            raise RuntimeError("sim process did not start")
        self.uris, self.broadcast_uri, self.address_ids = self._conn.recv()
        self.ports = [int(u.rsplit(":", 1)[1]) for u in self.uris]

    def counts(self) -> np.ndarray:
        self._conn.send("counts")
        return self._conn.recv()

    def stop(self) -> None:
        self._conn.send("stop")
        self._conn.poll(5)
        self._proc.join(timeout=5)


def _loop(send_tick, seconds=SECONDS):
    """Call send_tick() at RATE for `seconds`; returns per-tick send durations (s)."""
    durations, t0 = [], time.monotonic()
    next_t = t0
    while next_t - t0 < seconds:
        a = time.perf_counter()
        send_tick()
        durations.append(time.perf_counter() - a)
        next_t += 1.0 / RATE
        time.sleep(max(0.0, next_t - time.monotonic()))
    return np.array(durations), time.monotonic() - t0


def _rates(server, before, elapsed):
    time.sleep(0.1)  # let the last datagrams land
    d = server.counts() - before
    return d[:, 0].sum() / elapsed, d[:, 1].sum() / elapsed


def run_cflib(tmp_path, packed: bool):
    server = SimProcess(broadcast=packed)
    cfg = RadioConfig(toc_cache=str(tmp_path / "toc"), pack_poses=packed, sim_broadcast=server.broadcast_uri or "")
    sink = None
    if packed:
        sink = PoseBroadcaster({f"cf{k}": a for k, a in enumerate(server.address_ids)},
                               UdpBroadcast(server.broadcast_uri)).start(RATE)
    drivers = [CrazyflieDriver(f"cf{k}", uri, cfg, pose_sink=sink) for k, uri in enumerate(server.uris)]
    t0 = time.monotonic()
    for d in drivers:
        d.connect(5.0)
    connect_s = time.monotonic() - t0
    starts = grid_starts(N)

    def tick():
        now = time.monotonic()
        for k, d in enumerate(drivers):
            d.send_position(starts[k] + [0, 0, 0.3], 0.0)
            d.send_external_pose(Pose(now, starts[k]))

    time.sleep(0.3)
    before = server.counts()
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    durations, elapsed = _loop(tick)
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (cpu1.ru_utime - cpu0.ru_utime + cpu1.ru_stime - cpu0.ru_stime) / elapsed
    sp, poses = _rates(server, before, elapsed)
    per_drone_ms = np.percentile(durations, 99) / N * 1e3
    median_ms = np.median(durations) / N * 1e3
    lost = sum(not d.telemetry().connected for d in drivers)
    radio_packets = (sink.packets_sent / elapsed) if sink else poses
    for d in drivers:
        d.disconnect()
    if sink:
        sink.close()
    server.stop()
    return {"setpoints_per_s": sp, "poses_per_s": poses, "pose_packets_per_s": radio_packets,
            "send_p99_ms_per_drone": per_drone_ms, "send_median_ms_per_drone": median_ms,
            "connect_s": connect_s, "lost": lost, "client_cpu": cpu}


def run_raw():
    """Baseline: identical datagrams from plain sockets, no cflib, no driver."""
    server = SimProcess()
    socks = []
    for port in server.ports:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.connect(("127.0.0.1", port))
        socks.append(s)
    sp = bytes((0x7C,)) + struct.pack("<Bffff", 7, 0.5, 0.5, 0.3, 0.0)
    pose = bytes((0x6D,)) + struct.pack("<B7f", 8, 0.5, 0.5, 0.0, 0, 0, 0, 1)

    def tick():
        for s in socks:
            s.send(sp)
            s.send(pose)

    before = server.counts()
    durations, elapsed = _loop(tick)
    r = _rates(server, before, elapsed)
    for s in socks:
        s.close()
    server.stop()
    return {"setpoints_per_s": r[0], "poses_per_s": r[1], "send_p99_ms_per_drone": np.percentile(durations, 99) / N * 1e3,
            "send_median_ms_per_drone": np.median(durations) / N * 1e3}


def _median(runs: list[dict]) -> dict:
    return {k: float(np.median([r[k] for r in runs])) for k in runs[0]}


def test_bench_crtp_streaming_10_drones_100hz(tmp_path):
    """Three runs of each, medians asserted (the machine is shared: single runs are noisy)."""
    target = N * RATE
    runs = {"raw": [], "unpacked": [], "packed": []}
    for _ in range(3):
        runs["raw"].append(run_raw())
        runs["unpacked"].append(run_cflib(tmp_path, packed=False))
        runs["packed"].append(run_cflib(tmp_path, packed=True))
    raw, unpacked, packed = (_median(runs[k]) for k in ("raw", "unpacked", "packed"))
    print(f"\nCRTP streaming, {N} drones x {RATE:g} Hz, {SECONDS:g} s, median of 3 (target {target:.0f}/s each):")
    for name, r in (("raw sockets (baseline)", raw), ("cflib driver, extpose", unpacked),
                    ("cflib driver, packed", packed)):
        extra = (f", pose packets {r['pose_packets_per_s']:.0f}/s, connect {r['connect_s']:.2f} s for {N}, "
                 f"lost {r['lost']:.0f}, client CPU {r['client_cpu']:.2f} core") if "connect_s" in r else ""
        print(f"  {name:<24} setpoints {r['setpoints_per_s']:7.1f}/s  poses {r['poses_per_s']:7.1f}/s  "
              f"send median {r['send_median_ms_per_drone']:.3f} p99 {r['send_p99_ms_per_drone']:.3f} ms/drone{extra}")
    for r in (unpacked, packed):
        assert r["setpoints_per_s"] >= 0.95 * target
        assert r["poses_per_s"] >= 0.95 * target
        assert r["send_median_ms_per_drone"] < 0.1  # a mailbox put: the caller never waits for the link
        assert r["lost"] == 0
    assert packed["pose_packets_per_s"] <= 0.55 * target  # two poses per packet


def _connect_all(tmp_path, cache: bool):
    world, server = _server()
    cfg = RadioConfig(toc_cache=str(tmp_path / "toc") if cache else "")
    drivers = [CrazyflieDriver(f"cf{k}", uri, cfg) for k, uri in enumerate(server.uris)]
    times = []
    for d in drivers:
        d.connect(5.0)
        times.append(d.connect_time)
    # parameter and log-port requests per drone (TOC, values, blocks): what the cache saves
    requests = sum(fw.counters.by_port.get(2, 0) + fw.counters.by_port.get(5, 0) for fw in server.firmware) / N
    for d in drivers:
        d.disconnect()
    server.stop()
    return float(np.median(times)), requests


def test_bench_connect_time_toc_cache(tmp_path):
    """Baseline: no TOC cache (every table entry fetched) vs cflib's TOC cache warm."""
    cold, cold_req = _connect_all(tmp_path, cache=False)
    _connect_all(tmp_path, cache=True)  # fills the cache
    warm, warm_req = _connect_all(tmp_path, cache=True)
    print(f"\nconnect time per drone (median of {N}): no cache {cold * 1e3:.1f} ms ({cold_req:.0f} packets), "
          f"TOC cache {warm * 1e3:.1f} ms ({warm_req:.0f} packets)")
    assert warm_req < cold_req - 40  # the cache skips the 48 TOC entries
    assert warm < 0.5
