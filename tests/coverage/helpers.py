"""Small builders for coverage tests."""
from __future__ import annotations

from pathlib import Path

from groundstation.core.arena import Arena, Box
from groundstation.coverage.cost import CoverageProblem
from groundstation.coverage.scenario import EventClass

SCENARIOS = Path(__file__).resolve().parents[3] / "shared" / "scenarios"
if not SCENARIOS.exists():                       # repo checked out elsewhere: look beside it
    SCENARIOS = Path("/work/shared/scenarios")


def uniform(m: int = 1, rate: float = 1.0) -> EventClass:
    return EventClass(m=m, rate=rate, density="uniform")


def gaussian(mean, sigma, m: int = 1, rate: float = 1.0) -> EventClass:
    return EventClass(m=m, rate=rate, density="gaussian", mean=list(mean), sigma=list(sigma))


def problem(size, resolution, events, boxes=(), k=None) -> CoverageProblem:
    arena = Arena(list(size), resolution, [Box(list(lo), list(hi)) for lo, hi in boxes])
    arena.validate()
    return CoverageProblem.from_arena(arena, events, k)
