"""`[mission]`: the group system's settings and the demo's event stream."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from groundstation.coverage.scenario import EventClass
from groundstation.dispatch.dispatcher import DispatchConfig
from groundstation.dispatch.events import MAX_SERVICE_TIME
from groundstation.dispatch.geometry import SeparationConfig
from groundstation.planning.grid import PlannerConfig


@dataclass(frozen=True)
class MissionSection:
    """`[mission]`: the group system and the demo's event stream."""

    enabled: bool = True
    events: list[EventClass] = field(default_factory=lambda: [EventClass(m=1, rate=1.0, density="uniform")])
    event_rate: float = 0.2  # events per second of the Poisson stream
    event_count: int = 0  # events the stream generates (0: only events from the bus / CLI)
    first_event: float = 5.0  # s after the group system starts
    service_time: float = 3.0  # s each event keeps its UAVs
    service: Literal["fixed", "exponential"] = "fixed"
    coverage_method: Literal["fast", "algorithm3"] = "fast"
    coverage_restarts: int = 4
    coverage_cache: str = ""  # folder; "" = ~/.cache/groundstation/coverage
    # the coverage cost: "squared" (E[T^2], the report's eq. 4) or "mean" (E[T], f(x) = x in eq. 1)
    objective: Literal["squared", "mean"] = "squared"
    decision_period: float = 0.05  # s between decisions when nothing changed (arrivals, service ends)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    # UAVs sharing a point stand 0.6 m apart: beyond the default avoidance radius (0.5 m)
    dispatch: DispatchConfig = field(default_factory=lambda: DispatchConfig(separation=SeparationConfig(distance=0.6)))

    def validate(self) -> None:
        if not self.events:
            raise ValueError("events: at least one [[mission.events]] class is needed")
        if not 0 < self.event_rate <= 100:
            raise ValueError(f"event_rate: must be within (0, 100] events/s, got {self.event_rate}")
        if not 0 <= self.event_count <= 100_000:
            raise ValueError(f"event_count: must be within 0..100000, got {self.event_count}")
        if not 0 <= self.service_time <= MAX_SERVICE_TIME:
            raise ValueError(f"service_time: must be within 0..{MAX_SERVICE_TIME:g} s, got {self.service_time:g}")
        if not 0 <= self.first_event <= 86400:
            raise ValueError(f"first_event: must be within 0..86400 s, got {self.first_event:g}")
        if not 0 <= self.decision_period <= 1.0:
            raise ValueError(f"decision_period: must be within 0..1 s, got {self.decision_period:g}")
        if self.objective not in ("squared", "mean"):
            raise ValueError(f"objective: must be 'squared' or 'mean', got {self.objective!r}")
        if not 1 <= self.coverage_restarts <= 64:
            raise ValueError(f"coverage_restarts: must be within 1..64, got {self.coverage_restarts}")
