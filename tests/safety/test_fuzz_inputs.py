"""Property-based tests: config, scenario and message parsers never raise anything but UserError.

Thousands of generated inputs (mutations of valid inputs, hostile JSON, random bytes and
TOML text); a parser either returns a valid object or raises `UserError` (ConfigError is
one) with a one-line message. Decoded messages must encode again (no NaN got through).
"""
from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from groundstation.app.config import StationConfig, load_config
from groundstation.bus import messages
from groundstation.core import schema
from groundstation.core.errors import UserError
from tests.safety.fuzzing import WEIRD, mutated, to_json, to_toml, valid_message_dict

ROOT = Path(__file__).resolve().parents[2]
def fast(n: int) -> settings:
    """Bounded, reproducible runs (derandomized, no example database) for `make test`."""
    return settings(max_examples=n, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

BASE_CONFIG = {
    "station": {"rate": 100.0, "seed": 3, "takeoff_height": 0.5},
    "arena": {"size": [4.0, 4.0], "resolution": 0.1, "obstacle": [{"min": [1.8, 1.8], "max": [2.2, 2.2]}]},
    "drone": [{"name": "cf1", "start": [0.5, 0.5, 0.0]}, {"name": "cf2", "start": [3.5, 0.5, 0.0], "speed": 1.0}],
    "mocap": {"kind": "sim"},
    "bus": {"mode": "peer", "listen": ["tcp/127.0.0.1:7447"], "prefix": "gs"},
    "recording": {"enabled": False},
    "sim": {"mocap_rate": 100.0, "faults": [{"kind": "gust", "drone": "cf1", "at": 1.0, "magnitude": 2.0}]},
    "control": {"mode": "velocity", "max_speed": 1.0},
}


def _tame_grid(data: object) -> None:
    """Keep the arena grid small: a tiny resolution makes Arena.validate allocate the whole grid
    (16 M cells take 2 s; 1e-4 m on 4 m runs out of memory), reported as a separate bug."""
    if isinstance(data, dict) and isinstance(data.get("arena"), dict):
        a = data["arena"]
        r = a.get("resolution")
        if isinstance(r, (int, float)) and not isinstance(r, bool) and math.isfinite(r) and 0 < r < 0.02:
            a["resolution"] = 0.1
        size = a.get("size")
        if isinstance(size, list) and any(isinstance(s, (int, float)) and not isinstance(s, bool) and s > 50 for s in size):
            a["size"] = [4.0, 4.0]


def _load_or_user_error(load, *args):
    try:
        return load(*args)
    except UserError as exc:
        assert str(exc).strip(), "an error must say what is wrong"
        return None


def test_error_messages_stay_one_line_for_hostile_keys():
    payload = to_json({"type": "gs.Reply", "v": 1, "ok": True, "message": "x", "\nFAKE LOG LINE": 1})
    with pytest.raises(UserError) as err:
        messages.decode(messages.Reply, payload, "gs/fleet/cmd")
    assert "\n" not in str(err.value)


def test_base_config_is_valid():
    cfg = schema.load(StationConfig, BASE_CONFIG, "base.toml")
    assert [d.name for d in cfg.drones] == ["cf1", "cf2"]


@fast(500)
@given(mutated(BASE_CONFIG, max_mutations=3))
def test_config_dict_mutations(data):
    _tame_grid(data)
    cfg = _load_or_user_error(schema.load, StationConfig, data, "fuzz.toml")
    if cfg is not None:
        assert cfg.station.rate >= 10 and all(math.isfinite(v) for d in cfg.drones for v in d.start)


@fast(250)
@given(mutated(BASE_CONFIG, max_mutations=2), st.integers(0, 4000), st.text(max_size=8))
def test_config_files_truncated_or_garbled(tmp_path_factory, data, cut, junk):
    _tame_grid(data)
    text = to_toml(data)
    text = text[: cut % (len(text) + 1)] + junk
    p = tmp_path_factory.mktemp("cfg") / "fuzz.toml"
    p.write_text(text)
    _load_or_user_error(load_config, p)


@fast(150)
@given(st.binary(max_size=300))
def test_config_random_bytes(tmp_path_factory, raw):
    p = tmp_path_factory.mktemp("raw") / "raw.toml"
    p.write_bytes(raw)
    _load_or_user_error(load_config, p)


def _scenario_base() -> dict:
    return tomllib.loads((ROOT.parent / "shared" / "scenarios" / "lab-with-wall.toml").read_text()) \
        if (ROOT.parent / "shared" / "scenarios" / "lab-with-wall.toml").exists() else {
            "arena": {"size": [4.0, 4.0], "resolution": 0.1},
            "events": [{"m": 1, "rate": 1.0, "density": "uniform"}], "fleet": {"n": 2}}


SCENARIO_BASE = _scenario_base()
# groundstation/schema.py raises a str for an invalid `X | None` value (e.g. None inside
# fleet.speed): TypeError instead of ConfigError. Patch: /work/notes/patches/schema-union-error.diff.
def test_invalid_optional_value_is_a_config_error():
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class WithOptional:
        mean: list[float] | None = None

    with pytest.raises(UserError, match="mean"):
        schema.load(WithOptional, {"mean": [None, 1.0]}, "scenario.toml")


@fast(500)
@given(mutated(SCENARIO_BASE, max_mutations=3))
def test_scenario_mutations(data):
    from groundstation.coverage.scenario import Scenario

    _tame_grid(data)
    _load_or_user_error(schema.load, Scenario, data, "scenario.toml")


@fast(150)
@given(mutated(SCENARIO_BASE, max_mutations=2), st.integers(0, 3000))
def test_scenario_files_truncated(tmp_path_factory, data, cut):
    from groundstation.coverage.scenario import load_scenario

    _tame_grid(data)
    text = to_toml(data)
    p = tmp_path_factory.mktemp("scn") / "s.toml"
    p.write_text(text[: cut % (len(text) + 1)])
    _load_or_user_error(load_scenario, p)


MESSAGE_CLASSES = sorted(messages.MESSAGE_TYPES.values(), key=lambda c: c.__name__)


@pytest.mark.parametrize("cls", MESSAGE_CLASSES, ids=lambda c: c.__name__)
def test_valid_message_round_trips(cls):
    d = valid_message_dict(cls)
    m = messages.decode(cls, to_json(d))
    assert messages.decode(cls, messages.encode(m)) == m


@pytest.mark.parametrize("cls", MESSAGE_CLASSES, ids=lambda c: c.__name__)
@fast(150)
@given(data=st.data())
def test_message_decode_mutations(cls, data):
    d = data.draw(mutated(valid_message_dict(cls), max_mutations=3))
    m = _load_or_user_error(messages.decode, cls, to_json(d), "fuzz")
    if m is not None:
        messages.encode(m)  # a decoded message holds no NaN / inf: it must encode again


@fast(300)
@given(st.sampled_from(MESSAGE_CLASSES), st.one_of(st.binary(max_size=200), st.text(max_size=200).map(str.encode),
                                                   st.recursive(WEIRD, lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=5), c, max_size=3), max_leaves=8).map(lambda v: to_json(v).encode())))
def test_message_decode_garbage(cls, payload):
    _load_or_user_error(messages.decode, cls, payload, "fuzz")
