"""Coverage benchmarks (issue 4): fast optimiser vs the report's Algorithm 3 in the same run.

Targets: square-3-uavs-pairs to a converged optimum < 0.5 s; lab-with-wall < 2 s within 1%
of the best-known J; a 20 m x 20 m arena at 0.1 m with 6 boxes, n = 10, m = 1, 2, 3 < 10 s.
Also: the fast optimiser's time to reach Algorithm 3's final cost from the same start.
Times are medians of REPEAT runs after a warm-up (numba JIT excluded). The targets are
asserted on process CPU time (`time.process_time`, the same clock for Algorithm 3), because
the wall clock on the shared 2-core machine runs 2-5x higher under the other helpers' load;
wall medians are printed beside them.
"""
from __future__ import annotations

import statistics
import time
from pathlib import Path

import numpy as np
import pytest

from groundstation.coverage import CoverageProblem, cost, load_scenario, optimise
from groundstation.coverage.optimise import lloyd

SCENARIOS = Path(__file__).resolve().parents[3] / "shared" / "scenarios"
if not SCENARIOS.exists():
    SCENARIOS = Path("/work/shared/scenarios")
REPEAT = 3

BIG = """
[arena]
size = [20.0, 20.0]
resolution = 0.1
[[arena.obstacle]]
min = [3.0, 3.0]
max = [5.0, 8.0]
[[arena.obstacle]]
min = [8.0, 0.0]
max = [9.0, 7.0]
[[arena.obstacle]]
min = [12.0, 4.0]
max = [17.0, 5.5]
[[arena.obstacle]]
min = [2.0, 12.0]
max = [7.0, 13.0]
[[arena.obstacle]]
min = [10.0, 10.0]
max = [11.5, 18.0]
[[arena.obstacle]]
min = [14.0, 13.0]
max = [18.0, 16.0]
[[events]]
m = 1
rate = 3.0
density = "uniform"
[[events]]
m = 2
rate = 1.0
density = "gaussian"
mean = [15.0, 9.0]
sigma = [2.0, 1.5]
[[events]]
m = 3
rate = 1.0
density = "gaussian"
mean = [5.0, 17.0]
sigma = [1.5, 1.5]
[fleet]
n = 10
"""


def _bench(problem, speeds, start, name, target_s, best_known=None, alg3_iter=2000):
    optimise(problem, speeds, start=start, restarts=2)                # warm-up: JIT, caches
    fast_runs, cpu = [], []
    for _ in range(REPEAT):
        c = time.process_time()
        fast_runs.append(optimise(problem, speeds, start=start, seed=0))
        cpu.append(time.process_time() - c)
    fast_t = statistics.median(cpu)
    wall_t = statistics.median(r.seconds for r in fast_runs)
    fast = fast_runs[0]
    c = time.process_time()
    alg3 = optimise(problem, speeds, start=start, method="algorithm3", max_iter=alg3_iter)
    alg3_t = time.process_time() - c
    # same start, same target: time for the fast (single-start) iteration to reach Algorithm 3's J
    s0 = alg3.history[0]
    reach = []
    for _ in range(REPEAT):
        t = time.process_time()
        _, ev, _, evals = lloyd(problem, speeds, s0, target_cost=alg3.cost)
        reach.append((time.process_time() - t, ev.cost, evals))
    reach_t = statistics.median(r[0] for r in reach)
    reached = reach[0][1] <= alg3.cost
    print(f"\n[{name}] cells {len(problem.points)}, n {len(speeds)}, levels {list(problem.levels)}")
    print(f"  fast: J = {fast.cost:.5f} s^2, CPU median {fast_t:.3f} s over {REPEAT} "
          f"(runs {', '.join(f'{x:.3f}' for x in cpu)}), wall median {wall_t:.3f} s, "
          f"{fast.iterations} evaluations")
    print(f"  Algorithm 3: J = {alg3.cost:.5f} s^2 in CPU {alg3_t:.3f} s (wall {alg3.seconds:.3f} s), "
          f"{alg3.iterations} steps")
    print(f"  fast from Algorithm 3's start to its J: {reach_t:.4f} s "
          f"({'reached' if reached else 'converged above it: ' + f'{reach[0][1]:.5f}'}, {reach[0][2]} evaluations); "
          f"ratio fast/Algorithm3 = {reach_t / alg3_t:.4f}")
    if best_known:
        print(f"  best-known {best_known}: fast within {100 * (fast.cost / best_known - 1):+.3f}%")
    assert fast.cost <= alg3.cost
    assert fast_t < target_s, f"{name}: {fast_t:.3f} s >= {target_s} s"
    if best_known:
        assert fast.cost <= best_known * 1.01
    assert np.all(np.isfinite(fast.positions))
    assert cost(problem, fast.positions, speeds) == pytest.approx(fast.cost, rel=1e-12)
    return fast_t, alg3_t, reach_t


@pytest.mark.benchmark
@pytest.mark.timeout(600)
def test_bench_square_3_uavs_pairs():
    sc = load_scenario(SCENARIOS / "square-3-uavs-pairs.toml")
    pr = CoverageProblem.from_scenario(sc)
    _bench(pr, sc.fleet.speeds, sc.fleet.start, "square-3-uavs-pairs", 0.5, 13.540)


@pytest.mark.benchmark
@pytest.mark.timeout(600)
def test_bench_lab_with_wall():
    sc = load_scenario(SCENARIOS / "lab-with-wall.toml")
    pr = CoverageProblem.from_scenario(sc)
    _bench(pr, sc.fleet.speeds, sc.fleet.start, "lab-with-wall", 2.0, 1.8624)


@pytest.mark.benchmark
@pytest.mark.timeout(1800)                 # Algorithm 3 needs minutes of wall time when loaded
def test_bench_20m_six_boxes_n10(tmp_path):
    p = tmp_path / "big.toml"
    p.write_text(BIG)
    sc = load_scenario(p)
    t = time.perf_counter()
    pr = CoverageProblem.from_scenario(sc)
    print(f"\n[20 m arena] problem build (cells, geodesic visibility) {time.perf_counter() - t:.3f} s")
    _bench(pr, sc.fleet.speeds, None, "20 m x 20 m, 6 boxes, n = 10, m = 1,2,3", 10.0, alg3_iter=600)
