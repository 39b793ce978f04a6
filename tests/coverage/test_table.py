"""CoverageTable: every k precomputed for equal speeds, on demand for mixed, cached on disk."""
import json

import numpy as np
import pytest

from groundstation.core.arena import Arena
from groundstation.core.errors import UserError
from groundstation.coverage import CoverageProblem, CoverageTable, cost
from groundstation.coverage import table as table_mod
from groundstation.coverage.scenario import EventClass, FleetSpec, Scenario


def scenario(speeds):
    arena = Arena([4.0, 4.0], 0.1)
    ev = [EventClass(1, 1.0, "uniform"), EventClass(2, 1.0, "uniform")]
    return Scenario(arena, ev, FleetSpec(len(speeds), list(speeds)))


def test_equal_speeds_precomputes_every_k_and_reloads_from_disk(tmp_path, monkeypatch):
    sc = scenario([1.0, 1.0, 1.0])
    t = CoverageTable(sc, restarts=4, cache_dir=tmp_path, progress=False)
    assert sorted(t.entries) == [(1.0,), (1.0, 1.0), (1.0, 1.0, 1.0)]
    assert t.path.exists() and t.path.parent == tmp_path
    # k = 1: the m = 2 class is clamped to m = 1 -> the second moment at the centre
    p1 = t.positions_for([1.0])
    assert p1.shape == (1, 2) and p1[0] == pytest.approx([2.0, 2.0], abs=1e-3)
    # k = 2, equal m=1 / m=2 rates: both UAVs at the centroid (Fig. 3)
    assert t.positions_for([1.0, 1.0]) == pytest.approx(np.full((2, 2), 2.0), abs=1e-3)
    k3 = t.positions_for([1.0, 1.0, 1.0])
    assert t.cost_for([1.0] * 3) == pytest.approx(cost(t.problem, k3, np.ones(3)), rel=1e-9)
    # a second table for the same content loads from disk, computing nothing
    monkeypatch.setattr(table_mod, "optimise", lambda *a, **k: pytest.fail("recomputed"))
    t2 = CoverageTable(sc, restarts=4, cache_dir=tmp_path, progress=False)
    assert t2.positions_for([1.0, 1.0, 1.0]) == pytest.approx(k3)
    # other content -> other key
    assert CoverageTable(scenario([1.0, 1.0]), restarts=4, cache_dir=tmp_path,
                         progress=False, precompute=False).key != t.key


def test_mixed_speeds_on_demand_rows_follow_the_input_order(tmp_path):
    sc = scenario([1.0, 0.5, 0.5])
    t = CoverageTable(sc, restarts=4, cache_dir=tmp_path, progress=False)
    assert t.entries == {}
    a = t.positions_for([1.0, 0.5])
    b = t.positions_for([0.5, 1.0])
    assert list(t.entries) == [(0.5, 1.0)]
    assert b == pytest.approx(a[::-1])
    J = cost(t.problem.for_fleet_size(2), a, np.array([1.0, 0.5]))
    J_swapped = cost(t.problem.for_fleet_size(2), a, np.array([0.5, 1.0]))
    assert J <= J_swapped + 1e-12
    saved = json.loads(t.path.read_text())
    assert saved["key"] == t.key and saved["entries"][0]["speeds"] == [0.5, 1.0]
    assert len(t.sub_multisets()) == 5        # {1}, {.5}, {.5,.5}, {.5,1}, {.5,.5,1}


def test_bad_requests_and_damaged_cache(tmp_path):
    sc = scenario([1.0, 1.0])
    t = CoverageTable(sc, restarts=2, cache_dir=tmp_path, progress=False, precompute=False)
    with pytest.raises(UserError):
        t.positions_for([1.0, 1.0, 1.0])
    with pytest.raises(UserError):
        t.positions_for([0.0])
    t.path.write_text('{"key": "%s", "entries": [{"speeds": [1.0], "positions": "junk"}]}' % t.key)
    t3 = CoverageTable(sc, restarts=2, cache_dir=tmp_path, progress=False, precompute=False)
    assert t3.entries == {}


def test_clamped_problem_equals_problem_with_m_equal_k():
    sc = scenario([1.0, 1.0])
    pr = CoverageProblem.from_scenario(sc)
    k1 = pr.for_fleet_size(1)
    assert k1.levels == (1,) and k1.weights.sum() == pytest.approx(1.0)
    assert pr.for_fleet_size(2) is pr
