"""Experiment benchmarks (make bench): the placement experiment of issue 6 on both shipped
scenarios, seeds, load sweep, and the event-driven simulation vs a time-stepped baseline.

Targets: multi-class coverage has the lowest mean waiting time on both shipped scenarios
(seed 1, and on at least 4 of 5 seeds); 300 events on a shipped scenario take < 30 s of
CPU with cached coverage tables (the command: "well under a minute"); the event-driven
simulation is >= 3x faster than ticking every 0.05 s and agrees with it within 3 dt.
Figures are printed (-s); times are process CPU time, wall time in brackets (shared machine).
"""
import time

import numpy as np
import pytest

from groundstation.app.commands.experiment import format_run
from groundstation.coverage import load_scenario
from groundstation.mission.experiment import ExperimentConfig, run_experiment
from tests.experiment.helpers import SCENARIOS

pytestmark = [pytest.mark.benchmark, pytest.mark.timeout(1800)]
NAMES = ("square-3-uavs-pairs.toml", "lab-with-wall.toml")


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("coverage-cache")


def timed(sc, cfg, cache):
    c0, w0 = time.process_time(), time.perf_counter()
    res = run_experiment(sc, cfg, cache_dir=cache)
    return res, time.process_time() - c0, time.perf_counter() - w0


@pytest.mark.parametrize("name", NAMES)
def test_multiclass_wins_on_the_shipped_scenario(name, cache):
    sc = load_scenario(SCENARIOS / name)
    cold, cpu_cold, wall_cold = timed(sc, ExperimentConfig(events=300, seed=1), cache)
    res, cpu, wall = timed(sc, ExperimentConfig(events=300, seed=1), cache)
    print(f"\n{format_run(res)}")
    print(f"{name}: 300 events x 4 strategies: cold (tables built) {cpu_cold:.1f} s CPU [{wall_cold:.1f} s wall], "
          f"cached {cpu:.1f} s CPU [{wall:.1f} s wall]")
    assert cold.to_dict() == res.to_dict()
    assert all(r.served == 300 and r.failed == 0 for r in res.results)
    assert res.best().name == "multiclass"
    assert cpu < 30.0
    wins, rows = 0, []
    for seed in range(1, 6):
        r = res if seed == 1 else run_experiment(sc, ExperimentConfig(events=300, seed=seed), cache_dir=cache)
        wins += r.best().name == "multiclass"
        rows.append(f"  seed {seed}: " + "  ".join(f"{x.name} {x.mean:.3f}/{x.p95:.2f}" for x in r.results))
    print(f"{name}: mean/p95 waiting time (s) per seed; multi-class lowest mean on {wins}/5 seeds")
    print("\n".join(rows))
    assert wins >= 4


@pytest.mark.parametrize("name", NAMES)
def test_load_sweep(name, cache):
    sc = load_scenario(SCENARIOS / name)
    print(f"\n{name}: 150 events, seed 1, service 3 s; mean wait (s) per strategy and events that queued")
    for rate in (0.02, 0.05, 0.1, 0.2):
        r = run_experiment(sc, ExperimentConfig(events=150, seed=1, rate=rate), cache_dir=cache)
        print(f"  rate {rate:>4}/s: " + "  ".join(f"{x.name} {x.mean:.3f} (q{x.queued})" for x in r.results)
              + f"  -> best {r.best().name}")
        assert all(x.served == 150 for x in r.results)
        if rate <= 0.05:
            assert r.best().name == "multiclass"


def test_event_driven_vs_time_stepped(cache):
    sc = load_scenario(SCENARIOS / "lab-with-wall.toml")
    dt = 0.05
    ev, cpu_ev, wall_ev = timed(sc, ExperimentConfig(events=60, seed=1), cache)
    ts, cpu_ts, wall_ts = timed(sc, ExperimentConfig(events=60, seed=1, dt=dt), cache)
    diff = max(abs(a.mean - b.mean) for a, b in zip(ev.results, ts.results))
    worst = max(float(np.max(np.abs(a.waiting - b.waiting))) for a, b in zip(ev.results, ts.results))
    print(f"\nlab-with-wall, 60 events x 4 strategies: event-driven {cpu_ev:.2f} s CPU [{wall_ev:.2f}], "
          f"time-stepped dt = {dt} s {cpu_ts:.2f} s CPU [{wall_ts:.2f}] -> {cpu_ts / cpu_ev:.1f}x; "
          f"mean waits differ by <= {diff:.3f} s, single waits by <= {worst:.3f} s")
    for a, b in zip(ev.results, ts.results):
        print(f"  {a.name}: {a.mean:.3f} s event-driven, {b.mean:.3f} s stepped")
    assert cpu_ts > 3 * cpu_ev
    assert diff < 3 * dt
