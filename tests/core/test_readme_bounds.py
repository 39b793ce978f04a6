"""README.md lists the bounds of every bus command argument and every numeric config field (issue 16):
a field or argument added without its bound in the README fails here."""
from __future__ import annotations

import dataclasses
import re
import typing
from pathlib import Path

import pytest

from drivers.radio import RadioConfig
from groundstation.app.config import MocapSection
from groundstation.bus.config import BusSection
from groundstation.bus.messages import COMMAND_ARGS, EventRequest
from groundstation.control.config import CONTROL_LIMITS, GAIN_BOUNDS, ControlConfig, EstimatorConfig, ProfileConfig
from groundstation.dispatch.dispatcher import DispatchConfig
from groundstation.dispatch.geometry import SeparationConfig
from groundstation.loop.config import DroneSection, StationSection
from groundstation.mission.config import MissionSection
from groundstation.planning.grid import PlannerConfig
from groundstation.recording.config import RecordingSection
from groundstation.safety.config import BatteryConfig, CrashConfig, GeofenceConfig, LinkConfig, MocapLossConfig
from sim.config import FaultSpec, SimConfig

README = (Path(__file__).resolve().parents[2] / "README.md").read_text()
SECTIONS = [StationSection, DroneSection, MocapSection, BusSection, RecordingSection, SimConfig, FaultSpec, ControlConfig,
            ProfileConfig, EstimatorConfig, MissionSection, PlannerConfig, DispatchConfig, SeparationConfig,
            MocapLossConfig, BatteryConfig, GeofenceConfig, CrashConfig, LinkConfig, RadioConfig]
UNBOUNDED = {"max_tie_combinations", "ext_pos_std"}  # internal search limit; any std >= 0 (0: not set)


def _numeric_fields(cls) -> list[str]:
    hints = typing.get_type_hints(cls)
    return [f.name for f in dataclasses.fields(cls)
            if hints[f.name] in (int, float, float | None) and f.name not in UNBOUNDED]


@pytest.mark.parametrize("cls", SECTIONS, ids=lambda c: c.__name__)
def test_every_numeric_config_field_has_its_bound_in_the_readme(cls):
    missing = [n for n in _numeric_fields(cls) if f"`{n}`" not in README and not re.search(rf"`[^`]*\b{n}\b[^`]*`", README)]
    assert not missing, f"README.md lists no bound for {cls.__name__}: {missing}"


def test_every_command_argument_and_gain_bound_is_in_the_readme():
    for action, args in COMMAND_ARGS.items():
        assert f"`{action}`" in README, action
        for name in args:
            assert f"`args.{name}`" in README, (action, name)
    for name in [f.name for f in dataclasses.fields(EventRequest)]:
        assert f"`{name}`" in README
    for name, hi in GAIN_BOUNDS.items():
        row = next((line for line in README.splitlines() if f"`{name}`" in line and line.startswith("| `")), "")
        assert f"{hi:g}" in row, (name, hi, row)
    for name in CONTROL_LIMITS:
        assert f"`{name}`" in README, name
