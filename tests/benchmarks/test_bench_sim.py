"""Simulator speed: 10 and 50 drones hovering at 1 kHz physics, real-time factor.

Measured on the fleet loop's own path (each 10 ms tick: clock.sleep_until -> world.advance,
mocap.latest(), one SimDriver.send_attitude per drone), median of 3 runs, CPU time of this
process (the machine is shared). Baseline side by side: the same rigid body stepped by
plain vectorised numpy RK4 (sim.dynamics.rk4_step_np), no firmware, no mocap.
Targets (issue 3): 10 drones >= 50x real time, 50 drones >= 5x.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from drivers.sim import make_sim_fleet
from groundstation.loop.clock import SimClock
from sim.config import SimConfig
from sim.dynamics import rk4_step_np
from sim.params import QuadParams

pytestmark = pytest.mark.benchmark
ROOT = Path(__file__).resolve().parents[2]


def _grid(n):
    side = int(np.ceil(np.sqrt(n)))
    return np.array([[0.5 * (k % side), 0.5 * (k // side), 0.0] for k in range(n)])


def fleet_loop_rtf(n: int, sim_seconds: float) -> tuple[float, float]:
    """(real-time factor, worst altitude error at the end) of n drones taking off to 1 m and
    hovering under a simple altitude-hold attitude controller, through the driver interface."""
    clock = SimClock()
    world, drivers, mocap = make_sim_fleet([f"cf{k}" for k in range(n)], _grid(n), clock, SimConfig(seed=1), 1)
    for d in drivers.values():
        d.connect()
    order = list(drivers.values())
    m, g = world.params.mass, world.params.g
    z_prev = np.zeros(n)
    clock.sleep_until(0.01)
    for d in order:
        d.send_attitude(0.0, 0.0, 0.0, 0.0)  # unlock
    ticks = int(round(sim_seconds / 0.01))
    t0 = time.process_time()
    for k in range(2, ticks + 2):
        clock.sleep_until(k * 0.01)
        poses = mocap.latest()
        z = np.array([poses[d.name].position[2] for d in order])
        vz = (z - z_prev) / 0.01
        z_prev = z
        thrust = m * (g + 4.0 * (1.0 - z) - 3.0 * vz)
        for d, f in zip(order, thrust.tolist()):
            d.send_attitude(0.0, 0.0, 0.0, f)
    elapsed = time.process_time() - t0
    return sim_seconds / elapsed, float(np.max(np.abs(world.positions[:, 2] - 1.0)))


def numpy_rk4_rtf(n: int, steps: int) -> float:
    """Baseline: plain numpy RK4 of the same rigid body at 1 kHz, rotors held at hover."""
    p = QuadParams()
    prm = p.as_array()
    w_h = p.hover_pwm() * p.omega_slope + p.omega_offset
    x = np.zeros((n, 17))
    x[:, 0:3] = _grid(n) + [0.0, 0.0, 1.0]
    x[:, 9] = 1.0
    x[:, 13:17] = w_h
    wt, health, wind = np.full((n, 4), w_h), np.ones((n, 4)), np.zeros((n, 3))
    t0 = time.process_time()
    for _ in range(steps):
        x = rk4_step_np(x, 1e-3, wt, health, wind, prm)
    return steps * 1e-3 / (time.process_time() - t0)


def cold_compile_seconds() -> tuple[list[float], list[float]]:
    """Import plus first advance in a fresh interpreter with an empty numba cache (what the
    first test to touch the sim pays on a fresh clone); the cached path is measured too."""
    code = ("import time; t=time.perf_counter(); c=time.process_time(); import numpy as np; "
            "from sim.world import SimWorld; from sim.mocap import SimMocap; "
            "w=SimWorld(['a'], np.zeros((1,3))); w.advance(0.01); SimMocap(w).latest(); "
            "print(time.perf_counter()-t, time.process_time()-c)")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=str(ROOT))
        out = [[float(v) for v in subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT,
                                                 capture_output=True, text=True, check=True,
                                                 timeout=300).stdout.split()] for _ in range(2)]
    return out[0], out[1]


@pytest.mark.parametrize("n,sim_seconds,target", [(10, 10.0, 50.0), (50, 4.0, 5.0)])
def test_fleet_loop_real_time_factor(n, sim_seconds, target):
    runs = [fleet_loop_rtf(n, sim_seconds) for _ in range(3)]
    rtf = float(np.median([r[0] for r in runs]))
    base = float(np.median([numpy_rk4_rtf(n, 300) for _ in range(3)]))
    print(f"\n[sim] {n} drones, 1 kHz physics + 500 Hz firmware + 100 Hz mocap and setpoints: "
          f"{rtf:.1f}x real time (runs {', '.join(f'{r[0]:.1f}' for r in runs)}); "
          f"baseline numpy RK4 (physics only): {base:.1f}x; target >= {target:g}x")
    assert all(r[1] < 0.05 for r in runs), "the benchmark fleet did not hover"
    assert rtf >= target


def test_jit_compile_time():
    (cold_wall, cold_cpu), (warm_wall, warm_cpu) = cold_compile_seconds()
    print(f"\n[sim] import + first advance + first mocap frame: empty numba cache {cold_cpu:.1f} s CPU "
          f"({cold_wall:.1f} s wall), cached {warm_cpu:.2f} s CPU ({warm_wall:.2f} s wall)")
    assert warm_cpu < 3.0 and cold_cpu < 30.0
