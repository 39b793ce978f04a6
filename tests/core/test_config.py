"""Station config validation: good files load; each bad field is one line naming file and field."""
from __future__ import annotations

import subprocess
import sys

import pytest

from groundstation.app.cli import main
from groundstation.app.config import load_config
from groundstation.core.errors import ConfigError

GOOD = """
[arena]
size = [4.0, 4.0]
resolution = 0.05
[[arena.obstacle]]
min = [1.8, 1.8]
max = [2.2, 2.2]
[[drone]]
name = "cf1"
start = [0.5, 0.5, 0.0]
[[drone]]
name = "cf2"
start = [3.5, 0.5, 0.0]
"""


def test_shipped_configs_load():
    cfg = load_config("config/demo.toml")
    assert [d.name for d in cfg.drones] == ["cf1", "cf2", "cf3", "cf4"]
    assert cfg.all_sim and cfg.arena.shape == (80, 80)
    assert cfg.bus.listen == ["tcp/127.0.0.1:7447"] and not cfg.bus.multicast_scouting


def test_good_config(write_toml):
    cfg = load_config(write_toml(GOOD))
    assert cfg.station.rate == 100.0 and len(cfg.arena.obstacles) == 1


BAD = [
    ("[station]\nrate = 'fast'\n", "station.rate", "expected a number"),
    ("[station]\nrate = 5000.0\n", "station.rate", "10..500"),
    ("[station]\nspeed = 1.0\n", "station.speed", "unknown key"),
    ("[bus]\nmode = 'router'\n", "bus.mode", "must be one of"),
    ("[bus]\nprefix = 'a b'\n", "bus.prefix", "key chunks"),
    ("[bus]\nmode = 'client'\n", "bus.connect", "router endpoint"),
    ("[mocap]\nkind = 'optitrack'\n", "mocap.host", "needs the host"),
    ("[recording]\nenabled = 'yes'\n", "recording.enabled", "true or false"),
]


@pytest.mark.parametrize("extra,field,problem", BAD)
def test_bad_field_named(write_toml, extra, field, problem):
    path = write_toml(GOOD + extra)
    with pytest.raises(ConfigError) as exc:
        load_config(path)
    text = str(exc.value)
    assert str(path) in text and field in text and problem in text and "\n" not in text


DRONE_BAD = [
    ('name = "1cf"\nstart = [1.0, 1.0, 0.0]', "drone[2].name"),
    ('name = "cf3"\nstart = [1.0, 1.0]', "drone[2].start"),
    ('name = "cf3"\nstart = [9.0, 1.0, 0.0]', "drone[2].start"),
    ('name = "cf3"\nstart = [2.0, 2.0, 0.0]', "drone[2].start"),  # inside the obstacle
    ('name = "cf1"\nstart = [1.0, 1.0, 0.0]', "drone[2].name"),  # duplicate
    ('name = "cf3"\nstart = [0.55, 0.5, 0.0]', "drone[2].start"),  # too close
    ('name = "cf3"\ndriver = "crazyflie"\nstart = [1.0, 1.0, 0.0]', "drone[2].uri"),
    ('name = "cf3"\nuri = "bogus"\nstart = [1.0, 1.0, 0.0]', "drone[2].uri"),
    ('name = "cf3"\nstart = [1.0, 1.0, nan]', "drone[2].start[2]"),
]


@pytest.mark.parametrize("body,field", DRONE_BAD)
def test_bad_drone_named(write_toml, body, field):
    path = write_toml(GOOD + "[[drone]]\n" + body + "\n")
    with pytest.raises(ConfigError) as exc:
        load_config(path)
    assert field in str(exc.value), str(exc.value)


def test_cli_check_bad_file_exit_2_one_line(write_toml, capsys):
    path = write_toml(GOOD + "[station]\nrate = -1.0\n")
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "station.rate" in err and "Traceback" not in err


def test_cli_check_unreadable_and_unparsable(tmp_path, capsys):
    assert main(["check", str(tmp_path / "missing.toml")]) == 2
    assert "cannot read" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[arena\nsize=")
    assert main(["check", str(bad)]) == 2
    assert "TOML does not parse" in capsys.readouterr().err


def test_cli_check_subprocess_no_traceback(write_toml):
    path = write_toml(GOOD + "[[drone]]\nname = 3\n")
    r = subprocess.run([sys.executable, "-m", "groundstation", "check", str(path)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "drone[2].name" in r.stderr and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_cli_check_prints_summary(capsys):
    assert main(["check", "config/demo.toml"]) == 0
    out = capsys.readouterr().out
    assert "4 drone(s)" in out and "80 x 80 cells" in out


def test_bad_cli_argument_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["cmd", "jump"])
    assert exc.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def test_optional_field_wrong_type_is_one_line(write_toml):
    from dataclasses import dataclass

    from groundstation.core import schema

    @dataclass
    class Opt:
        x: list[float] | None = None

    with pytest.raises(ConfigError, match=r"f: x\[0\]: expected a number"):
        schema.load(Opt, {"x": ["a"]}, "f")


def test_unknown_key_lists_toml_names(write_toml):
    path = write_toml(GOOD.replace("[[arena.obstacle]]", "[[arena.walls]]"))
    with pytest.raises(ConfigError, match=r"arena.walls: unknown key \(allowed: obstacle, resolution, size\)"):
        load_config(path)
