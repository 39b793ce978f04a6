"""Small scenarios for the experiment tests."""
from __future__ import annotations

from pathlib import Path

from groundstation.core.arena import Arena, Box
from groundstation.coverage import EventClass, FleetSpec, Scenario

SCENARIOS = Path(__file__).resolve().parents[3] / "shared" / "scenarios"
if not SCENARIOS.exists():                       # repo checked out elsewhere
    SCENARIOS = Path("/work/shared/scenarios")

SMALL = """
[arena]
size = [4.0, 3.0]
resolution = 0.1

[[arena.obstacle]]
min = [1.9, 0.0]
max = [2.1, 1.8]

[[events]]
m = 1
rate = 2.0
density = "uniform"

[[events]]
m = 2
rate = 1.0
density = "gaussian"
mean = [3.0, 1.0]
sigma = [0.4, 0.4]

[fleet]
n = 3
speed = [1.0, 1.0, 0.5]
start = [[0.3, 0.3], [0.6, 0.3], [0.9, 0.3]]
"""


def small_scenario() -> Scenario:
    """A 4 x 3 m arena with a wall, uniform m = 1 events and a hot spot of m = 2 events."""
    arena = Arena([4.0, 3.0], 0.1, [Box([1.9, 0.0], [2.1, 1.8])])
    events = [EventClass(m=1, rate=2.0, density="uniform"),
              EventClass(m=2, rate=1.0, density="gaussian", mean=[3.0, 1.0], sigma=[0.4, 0.4])]
    return Scenario(arena, events, FleetSpec(n=3, speed=[1.0, 1.0, 0.5], start=[[0.3, 0.3], [0.6, 0.3], [0.9, 0.3]]))
