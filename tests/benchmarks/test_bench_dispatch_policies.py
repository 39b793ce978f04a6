"""Dispatch policies and the coverage objective (issue 18; make bench, figures printed with -s).

Targets:
- on the two shipped scenarios and tests/benchmarks/scenarios/hotspots.toml, in medium and
  heavy traffic, over 5 seeds: the sequential policy's mean waiting time (mean over the
  seeds) below the best of FCFS / use_busy / overtake in every setting, and at least 35 %
  below FCFS in heavy traffic; no class's p95 (pooled over the seeds) above FCFS's;
- a sequential decision for 10 UAVs and 20 queued events under 20 ms (process CPU time,
  median and 90th percentile), measured side by side with FCFS in the same process;
- objective = "mean" against the squared placement in light traffic on the shipped
  scenarios: lower mean waiting time, or the same placement (then the same waits), with the
  m UAVs of an event at its point as the cost assumes and at the default slots;
- the squared default reproduces today's best-known costs exactly (J of the fast optimiser).
"""
import dataclasses
import time
from pathlib import Path

import numpy as np
import pytest

from groundstation.coverage import CoverageProblem, cost, load_scenario, optimise
from groundstation.dispatch import DispatchConfig, Dispatcher, Event, GoTo, SeparationConfig
from groundstation.mission.experiment import POLICIES, SIM_DISPATCH, StudyConfig, run_study, t_interval
from groundstation.planning import PlanningGrid
from tests.benchmarks.test_bench_planning import random_arena
from tests.experiment.helpers import SCENARIOS

pytestmark = [pytest.mark.benchmark, pytest.mark.timeout(7200)]
HOTSPOTS = Path(__file__).parent / "scenarios" / "hotspots.toml"
# (scenario, traffic kind, medium, heavy): the issue's rates on the shipped scenarios, nominal
# utilisations (calibrated to rates by the study) on the hot spots
SETTINGS = [(SCENARIOS / "square-3-uavs-pairs.toml", "rates", 0.1, 0.2),
            (SCENARIOS / "lab-with-wall.toml", "rates", 0.2, 0.4),
            (HOTSPOTS, "utilisations", 0.25, 0.4)]
SEEDS = (1, 2, 3, 4, 5)
EVENTS = 500


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("coverage-cache")


def show(res) -> list[str]:
    rows = []
    for k, (rate, util) in enumerate(zip(res.rates, res.utilisations)):
        for s in res.settings:
            if s.level != k:
                continue
            d = res.summary(s)
            cls = "  ".join(f"m={m} {v['mean']:.2f}/{v['p95']:.1f}/{v['max']:.1f}" for m, v in d["by_class"].items())
            vs = d.get("vs_baseline")
            rel = "" if vs is None else (f"  vs FCFS {vs['diff']:+.2f} s [{vs['ci'][0]:+.2f}, {vs['ci'][1]:+.2f}] "
                                         f"({vs['relative']:+.1f} %)")
            plan = "" if "plan_ms" not in d else f"  plan median {d['plan_ms']['median']:.2f} ms"
            rows.append(f"  rate {rate:.3f}/s (rho {util:.2f}) {s.policy:10s} mean {d['mean_wait']:7.3f} s "
                        f"[{d['mean_wait_ci'][0]:.2f}, {d['mean_wait_ci'][1]:.2f}]  p95 {d['p95_wait']:6.2f}  "
                        f"{cls}  overtaken max {d['max_overtaken']:.1f} s{rel}{plan}")
    return rows


@pytest.mark.parametrize("path, kind, medium, heavy", SETTINGS, ids=[p.stem for p, *_ in SETTINGS])
def test_sequential_beats_every_other_policy(path, kind, medium, heavy, cache):
    sc = load_scenario(path)
    cfg = StudyConfig(events=EVENTS, seeds=SEEDS, placements=("multiclass",), policies=POLICIES,
                      **{kind: (medium, heavy)})
    c0, w0 = time.process_time(), time.perf_counter()
    res = run_study(sc, cfg, name=path.name, cache_dir=cache)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    print(f"\n{path.name}: {EVENTS} events x {len(SEEDS)} seeds x {len(POLICIES)} policies x 2 levels "
          f"in {cpu:.0f} s CPU [{wall:.0f} s wall]; mean [95% CI over seeds], p95, per class mean/p95/max")
    print("\n".join(show(res)))
    for k, level in enumerate(("medium", "heavy")):
        got = {q: res.setting("multiclass", q, k) for q in POLICIES}
        mean = {q: float(s.means.mean()) for q, s in got.items()}
        failed = {q: sum(r.failed for r in s.runs) for q, s in got.items()}
        assert len(set(failed.values())) == 1     # only events refused on arrival (too close to a wall): the same
        best_other = min(mean[q] for q in ("fcfs", "use_busy", "overtake"))
        gain = 1 - mean["sequential"] / mean["fcfs"]
        print(f"  {level}: sequential {mean['sequential']:.3f} s, best other {best_other:.3f} s, "
              f"{100 * gain:.1f} % below FCFS")
        assert mean["sequential"] < best_other
        if level == "heavy":
            assert gain >= 0.35
        seq_cls = res.summary(got["sequential"])["by_class"]
        fcfs_cls = res.summary(got["fcfs"])["by_class"]
        for m, v in seq_cls.items():
            assert v["p95"] <= fcfs_cls[m]["p95"], (level, m)


def decision_state(grid, policy, seed):
    """10 UAVs in service (ends staggered), 19 events queued; returns the dispatcher, the
    UAVs' positions and the 20th event, which arrives as the first service ends."""
    rng = np.random.default_rng(seed)
    free = grid.arena.centres[grid.free.ravel()]
    pick = lambda k: free[rng.choice(len(free), k, replace=False)]   # noqa: E731
    pos = np.column_stack([pick(10), np.ones(10)])
    d = Dispatcher(grid, np.ones(10), DispatchConfig(policy=policy))
    for i, q in enumerate(pick(10)):
        d.submit(Event(f"busy{i}", tuple(q), m=1, service_time=50.0 + 5 * i, arrival_time=0.0))
    ends = {a.uav: a.path.waypoints[-1] for a in d.tick(0.0, pos, np.ones(10, bool)) if isinstance(a, GoTo)}
    pos = np.array([ends[u] for u in range(10)])
    d.tick(1.0, pos, np.ones(10, bool))                    # all arrived: in service from t = 1
    for i, q in enumerate(pick(19)):
        d.submit(Event(f"q{i}", tuple(q), m=int(rng.choice([1, 2, 3], p=[0.6, 0.3, 0.1])), service_time=3.0,
                       arrival_time=2.0 + 0.1 * i))
    d.tick(4.0, pos, np.ones(10, bool))
    assert len(d.queue) == 19
    last = Event("q19", tuple(pick(1)[0]), m=2, service_time=3.0, arrival_time=51.0)
    return d, pos, last


def test_sequential_decision_10_uavs_20_queued_under_20_ms():
    grid = PlanningGrid(random_arena(100, 20, seed=5))
    times: dict[str, list[float]] = {"fcfs": [], "sequential": []}
    evals = []
    for seed in range(21):
        for policy in times:
            d, pos, last = decision_state(grid, policy, seed)
            c0 = time.process_time()
            d.submit(last)
            acts = d.tick(51.0, pos, np.ones(10, bool))           # busy0 ends: one UAV free, 20 queued
            dt = time.process_time() - c0
            assert any(isinstance(a, GoTo) for a in acts) or policy == "fcfs"
            if seed:                                                 # the first warms up
                times[policy].append(dt)
            if policy == "sequential":
                assert d.plan is not None and len(d.plan_ids) == 20
                evals.append(d.plan.evaluations)
    for policy, ts in times.items():
        ms = 1e3 * np.array(ts)
        print(f"\ndecision, 10 UAVs, 20 queued, 100x100 arena with obstacles, {policy}: median {np.median(ms):.2f} ms, "
              f"p90 {np.percentile(ms, 90):.2f} ms, max {ms.max():.2f} ms (CPU) over {len(ms)} decisions")
    print(f"plan: {np.median(evals):.0f} schedule evaluations (median)")
    seq = 1e3 * np.array(times["sequential"])
    assert np.median(seq) < 20.0 and np.percentile(seq, 90) < 20.0


def test_mean_objective_in_light_traffic_and_the_squared_default(cache):
    """Light traffic (0.005 events/s: the fleet is back in place for nearly every event), FCFS,
    the squared and the mean placement on the same streams. With the m UAVs of an event at
    the event point itself (separation 1 cm), as FORMAT.md's cost assumes, the mean placement
    must wait less (or be the same placement); so must it with the default 0.35 m separation,
    where the UAVs' slots around the event (chosen for the earliest last arrival) shorten the
    m-th travel by up to half the separation."""
    best_known = {"square-3-uavs-pairs": 13.540000000000047, "lab-with-wall": 1.862420382706829}
    for name in best_known:
        sc = load_scenario(SCENARIOS / f"{name}.toml")
        pr = CoverageProblem.from_scenario(sc)
        sq = optimise(pr, sc.fleet.speeds, start=sc.fleet.start)
        assert sq.cost == best_known[name]                       # today's value, bit for bit
        mn = optimise(pr.with_objective("mean"), sc.fleet.speeds, start=sc.fleet.start)
        e_sq = cost(pr.with_objective("mean"), sq.positions, sc.fleet.speeds)
        j_mn = cost(pr, mn.positions, sc.fleet.speeds)
        # one optimum for both objectives (up to the arena's symmetries): neither is preferred
        same = abs(mn.cost - e_sq) <= 1e-6 * e_sq and abs(j_mn - sq.cost) <= 1e-6 * sq.cost
        print(f"\n{name}: E[T] of the idle placements: squared {e_sq:.4f} s, mean {mn.cost:.4f} s "
              f"({100 * (mn.cost / e_sq - 1):+.2f} %); E[T^2]: {sq.cost:.4f} vs {j_mn:.4f} s^2; "
              f"{'equivalent optima' if same else 'different optima'}: {np.round(sq.positions, 2).tolist()} vs "
              f"{np.round(mn.positions, 2).tolist()}")
        for sep in (0.01, SIM_DISPATCH.separation.distance):
            base = dataclasses.replace(SIM_DISPATCH, separation=SeparationConfig(distance=sep))
            res = run_study(sc, StudyConfig(events=600, seeds=SEEDS, rates=(0.005,), placements=("squared", "mean"),
                                            policies=("fcfs",), dispatch=base), name=name, cache_dir=cache)
            a, b = res.setting("squared", "fcfs", 0), res.setting("mean", "fcfs", 0)
            diff, lo, hi = t_interval(b.means - a.means)
            cls = lambda s: " ".join(f"m={m} {v['mean']:.3f}" for m, v in res.summary(s)["by_class"].items())  # noqa: E731
            print(f"  separation {sep:.2f} m, 0.005 events/s, 600 events x {len(SEEDS)} seeds, FCFS: mean wait squared "
                  f"{a.means.mean():.4f} s ({cls(a)}), mean {b.means.mean():.4f} s ({cls(b)}); paired {diff:+.4f} s "
                  f"[{lo:+.4f}, {hi:+.4f}] ({100 * diff / a.means.mean():+.2f} %)")
            if same:                     # the same placement up to symmetry: no significant difference
                assert lo <= 0 <= hi
            else:                        # at the event point and at the default slots alike
                assert diff < 0
