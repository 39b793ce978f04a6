"""`[mission] objective` reaches the coverage table the station's group system uses: the
decision maker's table is built under that objective (its placement minimises E[T], not
E[T^2]), the default stays the report's squared cost, and a bad value is a config error
naming the field."""
import re
from pathlib import Path

import numpy as np
import pytest

from groundstation.app.config import load_config
from groundstation.core.errors import ConfigError
from groundstation.coverage import cost
from groundstation.mission.decisions import DecisionMaker, MakerSpec

ROOT = Path(__file__).resolve().parents[2]


def station_config(tmp_path, objective: str | None):
    text = (ROOT / "config" / "demo.toml").read_text()
    extra = f'coverage_cache = "{tmp_path / "cache"}"\n'
    if objective is not None:
        extra += f'objective = "{objective}"\n'
    text = re.sub(r"^\[mission\]\n", "[mission]\n" + extra, text, count=1, flags=re.M)
    p = tmp_path / f"station-{objective}.toml"
    p.write_text(text)
    return p


def maker(cfg):
    speeds = tuple(1.0 for _ in cfg.drones)
    return DecisionMaker(MakerSpec(cfg.arena, cfg.mission, speeds, tuple(d.name for d in cfg.drones), progress=False))


def test_the_station_table_follows_the_mission_objective(tmp_path):
    default = load_config(station_config(tmp_path, None))
    mean = load_config(station_config(tmp_path, "mean"))
    assert default.mission.objective == "squared" and mean.mission.objective == "mean"
    sq_maker, mn_maker = maker(default), maker(mean)
    assert sq_maker.table.problem.objective == "squared"
    assert mn_maker.table.problem.objective == "mean"
    assert sq_maker.table.key != mn_maker.table.key
    s = sq_maker.speeds
    p_sq, p_mn = sq_maker.table.positions_for(s), mn_maker.table.positions_for(s)
    sq_problem, mn_problem = sq_maker.table.problem, mn_maker.table.problem
    # each table holds the optimum of its own objective, and reports cost in it
    assert mn_maker.table.cost_for(s) == pytest.approx(cost(mn_problem, p_mn, s), rel=1e-12)
    assert cost(mn_problem, p_mn, s) < cost(mn_problem, p_sq, s)
    assert cost(sq_problem, p_sq, s) < cost(sq_problem, p_mn, s)
    assert np.abs(np.sort(p_mn, axis=0) - np.sort(p_sq, axis=0)).max() > 0.01


def test_a_bad_mission_objective_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match=r"mission\.objective"):
        load_config(station_config(tmp_path, "median"))
