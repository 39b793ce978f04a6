"""The study: confidence intervals, utilisation calibration, paired settings on one stream,
placements under both objectives, bad settings."""
import math

import numpy as np
import pytest
from scipy import stats

from groundstation.core.arena import Arena
from groundstation.core.errors import UserError
from groundstation.coverage import CoverageProblem, EventClass, FleetSpec, Scenario
from groundstation.mission.experiment import (
    StudyConfig,
    class_shares,
    class_travel,
    dispatch_for,
    policy_name,
    run_study,
    t_interval,
    utilisation_rate,
)
from tests.experiment.helpers import small_scenario


def test_t_interval_is_scipys():
    x = np.array([3.1, 2.4, 4.0, 3.3, 2.9])
    mean, lo, hi = t_interval(x, 0.9)
    want = stats.t.interval(0.9, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
    assert mean == pytest.approx(x.mean()) and (lo, hi) == pytest.approx(want)
    one = t_interval(np.array([2.0]))
    assert one[0] == 2.0 and math.isnan(one[1]) and math.isnan(one[2])


def test_class_travel_is_the_mean_distance_and_calibration_inverts():
    a = 6.0
    sc = Scenario(Arena([a, a], 0.05), [EventClass(1, 3.0, "uniform"), EventClass(2, 1.0, "uniform")],
                  FleetSpec(n=2, speed=[2.0, 2.0]))
    pr = CoverageProblem.from_scenario(sc)
    centre = np.array([[a / 2, a / 2], [a / 2, a / 2]])
    travel = class_travel(pr, centre, sc.fleet.speeds)
    mean_dist = a * (math.sqrt(2) + math.log(1 + math.sqrt(2))) / 6     # centre of a square to a uniform point
    assert travel[1] == pytest.approx(mean_dist / 2.0, rel=1e-3) and travel[2] == pytest.approx(travel[1])
    shares = class_shares(sc)
    assert shares == {1: 0.75, 2: 0.25}
    rate = utilisation_rate(0.5, 2, shares, 3.0, travel)
    busy = rate * (0.75 * 1 * (3.0 + travel[1]) + 0.25 * 2 * (3.0 + travel[2]))    # UAV-seconds per second
    assert busy / 2 == pytest.approx(0.5)


def test_policies_by_name():
    from groundstation.dispatch import DispatchConfig

    base = DispatchConfig(arrive_tolerance=1e-3)
    for name in ("fcfs", "use_busy", "overtake", "sequential"):
        d = dispatch_for(name, base)
        assert policy_name(d) == name and d.arrive_tolerance == 1e-3
    assert policy_name(DispatchConfig(allow_overtake=True)) == "overtake"


@pytest.fixture(scope="module")
def study(shared_cache):
    cfg = StudyConfig(events=14, seeds=(1, 2), rates=(0.05, 0.3), placements=("squared", "mean", "grid"),
                      policies=("fcfs", "sequential"), coverage_restarts=4)
    return run_study(small_scenario(), cfg, cache_dir=shared_cache)


def test_every_setting_of_a_seed_meets_the_same_stream(study):
    assert len(study.settings) == 2 * 3 * 2
    for k in range(2):
        for i, seed in enumerate((1, 2)):
            runs = [s.runs[i] for s in study.settings if s.level == k]
            assert all(r.seed == seed and r.served == 14 and r.failed == 0 for r in runs)
            assert len({tuple(r.ms) for r in runs}) == 1          # the same events, in stream order
    heavy = study.setting("grid", "fcfs", 1).means
    light = study.setting("grid", "fcfs", 0).means
    assert np.all(heavy >= light - 1e-9)                          # same positions, more traffic


def test_summary_fields_and_pairing(study):
    s = study.setting("squared", "sequential", 1)
    d = study.summary(s)
    waits, ms, over = s.pooled()
    assert d["served"] == 28 and d["mean_wait"] == pytest.approx(waits.mean())      # equal seeds: same mean
    assert d["by_class"]["2"]["max"] == pytest.approx(waits[ms == 2].max())
    assert d["max_overtaken"] == pytest.approx(over.max())
    ref = study.setting("squared", "fcfs", 1)
    assert d["vs_baseline"]["diff"] == pytest.approx(float(np.mean(s.means - ref.means)))
    assert d["vs_baseline"]["p95_by_class"]["1"]["baseline"] == study.summary(ref)["by_class"]["1"]["p95"]
    assert "vs_baseline" not in study.summary(ref)
    assert "plan_ms" in d and "plan_ms" not in study.summary(ref)


def test_the_two_objectives_are_two_placements(study, shared_cache):
    sq = study.setting("squared", "fcfs", 0)
    mn = study.setting("mean", "fcfs", 0)
    assert not np.array_equal(sq.pooled()[0], mn.pooled()[0])
    d = study.to_dict()
    assert [lv["rate"] for lv in d["levels"]] == [0.05, 0.3] and d["placements"] == ["squared", "mean", "grid"]
    assert set(d["travel"]) == {"1", "2"}


@pytest.mark.parametrize("kw, word", [
    (dict(rates=()), "traffic"), (dict(utilisations=(0.5,)), "traffic"), (dict(seeds=()), "seeds"),
    (dict(seeds=(1, 1)), "seeds"), (dict(policies=("fcfs", "fcfs")), "policies"),
    (dict(policies=("edf",)), "policies"), (dict(placements=("best",)), "placements"),
    (dict(baseline="overtake"), "baseline"), (dict(rates=(0.0,)), "rates"), (dict(events=0), "events"),
])
def test_bad_study_settings_are_user_errors(kw, word, tmp_path):
    base = dict(events=3, rates=(0.1,))
    with pytest.raises(UserError, match=word):
        run_study(small_scenario(), StudyConfig(**{**base, **kw}), cache_dir=tmp_path)
