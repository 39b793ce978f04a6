"""Benchmark: one control tick (estimation + control + avoidance) for 50 drones, target < 1 ms.

Baseline, same process: the straightforward design -- one filterpy KalmanFilter per drone
and the controller tick composed from the numpy laws (tests/control/reference_step.py).
"""
import time

import numpy as np
import pytest
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from scipy.linalg import block_diag

from groundstation.control.config import ControlConfig
from groundstation.control.controller import FleetController
from groundstation.control.estimator import FleetEstimator
from groundstation.mission.lissajous import lissajous_paths
from tests.control.reference_step import reference_step

N = 50
DT = 0.01


def _scene(seed=0):
    """50 drones on the figure eight (phase-spaced, both directions: many within r = 0.5 m)."""
    cfg = ControlConfig()
    paths = lissajous_paths(N, cfg, centre=(2.0, 2.0, 1.0), a=1.5, b=1.5)
    rng = np.random.default_rng(seed)
    start = np.array([p.waypoints[0] for p in paths])
    return cfg, paths, start, rng


def _poses(start, k, rng):
    z = start + 0.01 * k * np.array([0.1, 0.05, 0.0]) + rng.normal(0, 5e-4, start.shape)
    z[rng.random(len(z)) < 0.05] = np.nan  # a few frames lost
    return z


def _median_us(fn, ticks=400, warm=50):
    times = []
    for k in range(ticks + warm):
        t0 = time.perf_counter()
        fn(k)
        if k >= warm:
            times.append(time.perf_counter() - t0)
    return 1e6 * float(np.median(times)), 1e6 * float(np.percentile(times, 95))


class _PerDroneBaseline:
    def __init__(self, cfg, start):
        e = cfg.estimator
        self.kfs = []
        for z0 in start:
            kf = KalmanFilter(dim_x=6, dim_z=3)
            kf.x = np.array([z0[0], 0, z0[1], 0, z0[2], 0.0])
            kf.F = block_diag(*[np.array([[1, DT], [0, 1]])] * 3)
            kf.Q = block_diag(*[Q_discrete_white_noise(2, DT, e.accel_std ** 2)] * 3)
            kf.H = np.zeros((3, 6))
            kf.H[0, 0] = kf.H[1, 2] = kf.H[2, 4] = 1
            kf.R = np.eye(3) * e.meas_std ** 2
            self.kfs.append(kf)

    def tick(self, z, ctl, est_template, active, cfg):
        pos = np.empty((N, 3))
        vel = np.empty((N, 3))
        for i, kf in enumerate(self.kfs):
            kf.predict()
            if np.all(np.isfinite(z[i])):
                kf.update(z[i])
            pos[i], vel[i] = kf.x[[0, 2, 4]], kf.x[[1, 3, 5]]
        est_template.position, est_template.velocity = pos, vel
        return reference_step(ctl, DT, est_template, active)


@pytest.mark.benchmark
def test_bench_control_tick_50_drones():
    cfg, paths, start, rng = _scene()
    names = [f"cf{i}" for i in range(N)]
    est = FleetEstimator(names, cfg, DT)
    ctl = FleetController(N, cfg)
    for i, p in enumerate(paths):
        ctl.set_path(i, p.waypoints, p.speeds)
    active = np.ones(N, dtype=bool)
    e0 = est.update(0.0, start, np.zeros(N))
    d = np.linalg.norm(start[:, None] - start[None], axis=-1) + np.eye(N) * 9
    pairs = int(((d < cfg.avoidance_radius).sum()) // 2)
    state = {"near": 0}

    def fast(k):
        e = est.update((k + 1) * DT, _poses(start, k, rng), np.zeros(N))
        cmd = ctl.step(DT, e, active)
        state["near"] += int(cmd.avoiding.sum())

    fast_med, fast_p95 = _median_us(fast)

    base = _PerDroneBaseline(cfg, start)
    ctl2 = FleetController(N, cfg)
    for i, p in enumerate(paths):
        ctl2.set_path(i, p.waypoints, p.speeds)
    rng2 = np.random.default_rng(0)

    def slow(k):
        base.tick(_poses(start, k, rng2), ctl2, e0, active, cfg)

    slow_med, slow_p95 = _median_us(slow, ticks=100, warm=10)
    print(f"\n[control] one tick, {N} drones ({pairs} pairs within r, avoidance active on "
          f"{state['near'] / 450:.1f} drones/tick): batched KF + compiled tick median {fast_med:.0f} us "
          f"(p95 {fast_p95:.0f}); "
          f"per-drone filterpy + numpy-laws baseline median {slow_med:.0f} us (p95 {slow_p95:.0f}); "
          f"speed-up {slow_med / fast_med:.1f}x")
    assert pairs > 10 and state["near"] > 0
    assert fast_med < 1000.0, f"one tick took {fast_med:.0f} us (target < 1000 us)"


@pytest.mark.benchmark
def test_bench_lissajous_modes_and_methods():
    """Fig. 11/12 figures per control mode (report's position mode = baseline), and the
    Appendix C comparison table around four obstacles, as recorded in BENCHMARKS.md."""
    import dataclasses

    from groundstation.app.commands.pathfollow_compare import format_table
    from groundstation.control.config import METHODS
    from groundstation.mission.lissajous import compare_methods, run_lissajous

    t0 = time.perf_counter()
    rows = {}
    for mode in ("position", "velocity", "onboard"):
        rows[mode] = run_lissajous(1, dataclasses.replace(ControlConfig(), mode=mode)).drones[0]
    two = run_lissajous(2, ControlConfig())
    print("\n[control] Lissajous figure eight, Fig. 9 profile, 1 drone:")
    print("| mode | max error (cm) | RMS error (cm) | time (s) | nominal (s) |")
    print("|---|---:|---:|---:|---:|")
    for mode, d in rows.items():
        label = mode + (" (report IV-C1, baseline)" if mode == "position" else "")
        print(f"| {label} | {100 * d.max_error:.2f} | {100 * d.rms_error:.2f} | {d.time:.1f} | {d.nominal_time:.1f} |")
    worst = max(d.max_error for d in two.drones)
    print(f"[control] 2 drones, opposite directions (Fig. 13): max {100 * worst:.1f} cm, "
          f"RMS {100 * max(d.rms_error for d in two.drones):.2f} cm, closest pair {two.min_distance:.3f} m")
    res = compare_methods(list(METHODS), ControlConfig())
    print("[control] path-following methods, velocity mode, four obstacles:")
    for line in format_table(res, True):
        print(line)
    print(f"[control] wall time {time.perf_counter() - t0:.1f} s")
    v = rows["velocity"]
    assert v.max_error < 0.06 and v.rms_error < 0.02
    assert v.rms_error < rows["position"].rms_error  # recommendation VIII beats the report's position mode
    assert two.min_distance >= 0.25


@pytest.mark.benchmark
def test_bench_avoidance_scenarios():
    """Head-on and n-way crossings: report's Algorithm 1 (baseline) vs bias + prediction + repulsion."""
    import dataclasses

    from groundstation.mission.lissajous import run_crossing

    report = dataclasses.replace(ControlConfig(), avoidance_bias=0.0, avoidance_predict=0.0,
                                 avoidance_repulsion=0.0, avoidance_passes=1)
    alone = run_crossing(1).drones[0].time
    print(f"\n[control] crossings through one point, 0.4 m/s, r = 0.5 m; one drone alone: {alone:.2f} s")
    print("| drones | Algorithm 1 as printed: finished / closest (m) | this controller: slowest (s) / closest (m) |")
    print("|---:|---|---|")
    for n in (2, 4, 6, 8):
        b = run_crossing(n, report, timeout=25.0)
        r = run_crossing(n)
        fin = sum(np.isfinite(d.time) for d in b.drones)
        slow = max(d.time for d in r.drones)
        print(f"| {n} | {fin}/{n} finished, {b.min_distance:.3f} | {slow:.2f}, {r.min_distance:.3f} |")
        assert r.min_distance >= 0.25 and slow < 2 * alone * (1 if n == 2 else 1.5)
