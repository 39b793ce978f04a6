"""`groundstation coverage`: FORMAT.md output, plot, table, and every bad input -> exit 2, one line."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from groundstation.app.cli import main
from groundstation.coverage import CoverageProblem, cost, load_scenario
from tests.coverage.helpers import SCENARIOS

GOOD = """
[arena]
size = [4.0, 3.0]
resolution = 0.1

[[arena.obstacle]]
min = [1.9, 0.0]
max = [2.1, 2.0]

[[events]]
m = 1
rate = 0.7
density = "uniform"

[[events]]
m = 2
rate = 0.3
density = "gaussian"
mean = [3.0, 1.0]
sigma = [0.5, 0.6]

[fleet]
n = 3
speed = [1.0, 1.0, 0.5]
start = [[0.5, 0.5], [1.0, 0.5], [1.5, 0.5]]
"""


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def run(argv, capsys):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def test_json_output_is_exactly_the_format_object(tmp_path, capsys):
    p = write(tmp_path, GOOD)
    rc, out, err = run(["coverage", str(p), "--json", "--restarts", "4"], capsys)
    assert rc == 0
    obj = json.loads(out)
    assert set(obj) == {"positions", "cost"} and out.count("\n") == 1
    sc = load_scenario(p)
    P = np.asarray(obj["positions"])
    assert P.shape == (3, 2) and sc.arena.is_free(P).all()
    assert obj["cost"] == pytest.approx(cost(CoverageProblem.from_scenario(sc), P, sc.fleet.speeds), rel=1e-12)


def test_summary_plot_table_and_algorithm3(tmp_path, capsys):
    p = write(tmp_path, GOOD)
    png = tmp_path / "out.png"
    rc, out, err = run(["coverage", str(p), "--plot", str(png), "--table", "--restarts", "2",
                        "--cache-dir", str(tmp_path / "cache")], capsys)
    assert rc == 0 and png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    assert "J = " in out and "UAV 2: speed 0.5" in out and "k = 3" in out
    assert len(list((tmp_path / "cache").glob("*.json"))) == 1
    rc, out, err = run(["coverage", str(p), "--json", "--method", "algorithm3"], capsys)
    assert rc == 0 and len(json.loads(out)["positions"]) == 3


def test_plot_1d_and_3d(tmp_path, capsys):
    one = write(tmp_path, '[arena]\nsize = [5.0]\nresolution = 0.1\n[[events]]\nm = 1\nrate = 1.0\n'
                'density = "uniform"\n[fleet]\nn = 2\n', "one.toml")
    three = write(tmp_path, '[arena]\nsize = [2.0, 2.0, 1.0]\nresolution = 0.1\n[[arena.obstacle]]\n'
                  'min = [0.8, 0.0, 0.0]\nmax = [1.2, 1.2, 1.0]\n[[events]]\nm = 2\nrate = 1.0\n'
                  'density = "uniform"\n[fleet]\nn = 3\n', "three.toml")
    for p in (one, three):
        png = tmp_path / (p.stem + ".png")
        rc, out, err = run(["coverage", str(p), "--json", "--restarts", "2", "--plot", str(png)], capsys)
        assert rc == 0 and png.exists()
        assert load_scenario(p).arena.is_free(np.asarray(json.loads(out)["positions"])).all()


def test_shipped_scenarios_via_subprocess():
    root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run([sys.executable, "-m", "groundstation", "coverage",
                           str(SCENARIOS / "lab-with-wall.toml"), "--json"],
                          capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    obj = json.loads(proc.stdout)
    assert obj["cost"] <= 1.8624 * 1.01 and len(obj["positions"]) == 4


BAD = {
    "toml does not parse": ("[arena\nsize = 1", "TOML does not parse"),
    "unknown top key": ("colour = 3\n" + GOOD, "colour: unknown key"),
    "unknown key after fleet": (GOOD + "\ncolour = 3\n", "fleet.colour"),
    "unknown arena key": (GOOD.replace("resolution = 0.1", "resolution = 0.1\nfoo = 1"), "arena.foo"),
    "unknown event key": (GOOD.replace('density = "uniform"', 'density = "uniform"\nweight = 2'), "events[0].weight"),
    "unknown fleet key": (GOOD.replace("n = 3", "n = 3\nname = 'x'"), "fleet.name"),
    "unknown obstacle key": (GOOD.replace("max = [2.1, 2.0]", "max = [2.1, 2.0]\nheight = 1"), "obstacle[0].height"),
    "missing arena": (GOOD[GOOD.index("[[events]]"):], "arena: missing required field"),
    "missing size": (GOOD.replace("size = [4.0, 3.0]\n", ""), "arena.size"),
    "missing resolution": (GOOD.replace("resolution = 0.1\n", ""), "arena.resolution"),
    "missing m": (GOOD.replace("m = 1\n", ""), "events[0].m"),
    "missing rate": (GOOD.replace("rate = 0.7\n", ""), "events[0].rate"),
    "missing density": (GOOD.replace('density = "uniform"\n', ""), "events[0].density"),
    "missing mean": (GOOD.replace("mean = [3.0, 1.0]\n", ""), "events[1].mean"),
    "missing sigma": (GOOD.replace("sigma = [0.5, 0.6]\n", ""), "events[1].sigma"),
    "missing fleet": (GOOD[:GOOD.index("[fleet]")], "fleet"),
    "missing n": (GOOD.replace("n = 3\n", ""), "fleet.n"),
    "missing events": (GOOD[:GOOD.index("[[events]]")] + GOOD[GOOD.index("[fleet]"):], "events: missing"),
    "empty events": ("events = []\n" + GOOD[:GOOD.index("[[events]]")] + GOOD[GOOD.index("[fleet]"):],
                     "events: at least one"),
    "size string": (GOOD.replace("size = [4.0, 3.0]", 'size = "big"'), "arena.size"),
    "m float": (GOOD.replace("m = 1\n", "m = 1.5\n"), "events[0].m"),
    "m bool": (GOOD.replace("m = 1\n", "m = true\n"), "events[0].m"),
    "n string": (GOOD.replace("n = 3", 'n = "3"'), "fleet.n"),
    "rate nan": (GOOD.replace("rate = 0.7", "rate = nan"), "events[0].rate"),
    "speed string": (GOOD.replace("speed = [1.0, 1.0, 0.5]", 'speed = ["fast", 1.0, 1.0]'), "fleet.speed[0]"),
    "size 4 axes": (GOOD.replace("size = [4.0, 3.0]", "size = [4.0, 3.0, 1.0, 1.0]"), "arena.size"),
    "size zero": (GOOD.replace("size = [4.0, 3.0]", "size = [0.0, 3.0]"), "arena.size"),
    "resolution negative": (GOOD.replace("resolution = 0.1", "resolution = -0.1"), "arena.resolution"),
    "not whole cells": (GOOD.replace("size = [4.0, 3.0]", "size = [4.05, 3.0]"), "arena.size"),
    "obstacle outside": (GOOD.replace("max = [2.1, 2.0]", "max = [2.1, 3.5]"), "obstacle[0]"),
    "obstacle min >= max": (GOOD.replace("max = [2.1, 2.0]", "max = [1.9, 2.0]"), "obstacle[0].min"),
    "obstacle wrong dims": (GOOD.replace("max = [2.1, 2.0]", "max = [2.1, 2.0, 1.0]"), "obstacle[0]"),
    "free space empty": (GOOD.replace("min = [1.9, 0.0]\nmax = [2.1, 2.0]", "min = [0.0, 0.0]\nmax = [4.0, 3.0]"), "free space"),
    "m zero": (GOOD.replace("m = 1\n", "m = 0\n"), "events[0].m"),
    "m above n": (GOOD.replace("m = 2\n", "m = 4\n"), "events[1].m"),
    "rate zero": (GOOD.replace("rate = 0.7", "rate = 0.0"), "events[0].rate"),
    "density unknown": (GOOD.replace('density = "uniform"', 'density = "poisson"'), "events[0].density"),
    "uniform with mean": (GOOD.replace('density = "uniform"', 'density = "uniform"\nmean = [1.0, 1.0]'), "events[0].mean"),
    "mean outside": (GOOD.replace("mean = [3.0, 1.0]", "mean = [5.0, 1.0]"), "events[1].mean"),
    "mean dims": (GOOD.replace("mean = [3.0, 1.0]", "mean = [3.0]"), "events[1].mean"),
    "sigma zero": (GOOD.replace("sigma = [0.5, 0.6]", "sigma = [0.5, 0.0]"), "events[1].sigma"),
    "sigma dims": (GOOD.replace("sigma = [0.5, 0.6]", "sigma = [0.5, 0.6, 1.0]"), "events[1].sigma"),
    "n zero": (GOOD.replace("n = 3", "n = 0"), "fleet.n"),
    "speed count": (GOOD.replace("speed = [1.0, 1.0, 0.5]", "speed = [1.0, 1.0]"), "fleet.speed"),
    "speed zero": (GOOD.replace("speed = [1.0, 1.0, 0.5]", "speed = [1.0, 0.0, 0.5]"), "fleet.speed"),
    "start count": (GOOD.replace("[1.5, 0.5]]", "]").replace("[1.0, 0.5], ]", "[1.0, 0.5]]"), "fleet.start"),
    "start dims": (GOOD.replace("[1.5, 0.5]]", "[1.5, 0.5, 1.0]]"), "fleet.start[2]"),
    "start in obstacle": (GOOD.replace("[1.5, 0.5]]", "[2.0, 0.5]]"), "fleet.start[2]"),
    "start outside": (GOOD.replace("[1.5, 0.5]]", "[4.5, 0.5]]"), "fleet.start[2]"),
    "events not a table list": (GOOD.replace("[[events]]\nm = 1\nrate = 0.7\ndensity = \"uniform\"\n", "")
                                .replace("[[events]]", "[events_x]") + "\n", "events"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_every_bad_input_exits_2_with_one_line(tmp_path, capsys, case):
    text, field = BAD[case]
    p = write(tmp_path, text)
    rc, out, err = run(["coverage", str(p), "--json"], capsys)
    assert rc == 2, (case, err)
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert str(p) in lines[0] and field in lines[0], lines[0]


def test_unreadable_file_and_bad_flags(tmp_path, capsys):
    rc, out, err = run(["coverage", str(tmp_path / "missing.toml"), "--json"], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "missing.toml" in err
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00")
    rc, out, err = run(["coverage", str(tmp_path / "bin.toml")], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1
    p = write(tmp_path, GOOD)
    for flags in (["--method", "newton"], ["--restarts", "0"], ["--seed", "x"]):
        with pytest.raises(SystemExit) as exc:
            main(["coverage", str(p), *flags])
        assert exc.value.code == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1
    rc, out, err = run(["coverage", str(p), "--restarts", "1", "--plot", str(tmp_path / "no" / "dir" / "x.png")], capsys)
    assert rc == 2 and "--plot" in err and len(err.strip().splitlines()) == 1


def test_split_free_space(tmp_path, capsys):
    text = ('[arena]\nsize = [5.0]\nresolution = 0.1\n[[arena.obstacle]]\nmin = [2.0]\nmax = [3.0]\n'
            '[[events]]\nm = 1\nrate = 1.0\ndensity = "uniform"\n[fleet]\nn = {n}\n')
    p = write(tmp_path, text.format(n=1))
    rc, out, err = run(["coverage", str(p), "--json"], capsys)
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1 and "split" in err
    p = write(tmp_path, text.format(n=2))
    rc, out, err = run(["coverage", str(p), "--json"], capsys)
    x = np.sort(np.asarray(json.loads(out)["positions"])[:, 0])
    assert rc == 0 and x == pytest.approx([1.0, 4.0], abs=1e-3)
