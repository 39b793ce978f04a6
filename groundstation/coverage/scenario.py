"""Coverage scenario file (../shared/scenarios/FORMAT.md): arena, event classes, fleet.

`load_scenario(path)` reads and validates the TOML; every broken rule raises ConfigError
naming the file and the field (the CLI prints it as one line, exit 2).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from groundstation.core.arena import Arena
from groundstation.core.schema import load, read_toml


@dataclass(frozen=True)
class EventClass:
    """One `[[events]]` table: events needing `m` UAVs, relative `rate`, a density."""

    m: int
    rate: float
    density: Literal["uniform", "gaussian"]
    # Absent keys stay None. (Typed without "| None" on purpose: schema.load's Optional
    # handling raises a TypeError on a wrong-typed value instead of a ConfigError.)
    mean: list[float] = None  # type: ignore[assignment]
    sigma: list[float] = None  # type: ignore[assignment]

    def validate(self) -> None:
        if self.m < 1:
            raise ValueError(f"m: must be at least 1, got {self.m}")
        if not self.rate > 0:
            raise ValueError(f"rate: must be positive, got {self.rate}")
        if self.density == "gaussian":
            if self.mean is None:
                raise ValueError("mean: missing required field (density = 'gaussian')")
            if self.sigma is None:
                raise ValueError("sigma: missing required field (density = 'gaussian')")
            if any(not s > 0 for s in self.sigma):
                raise ValueError("sigma: every entry must be positive")
        else:
            for name in ("mean", "sigma"):
                if getattr(self, name) is not None:
                    raise ValueError(f"{name}: only allowed with density = 'gaussian'")


@dataclass(frozen=True)
class FleetSpec:
    """`[fleet]`: n UAVs, optional speeds (m/s, default 1.0) and start positions (m)."""

    n: int
    speed: list[float] = None  # type: ignore[assignment]   # None: absent (see EventClass)
    start: list[list[float]] = None  # type: ignore[assignment]

    def validate(self) -> None:
        if self.n < 1:
            raise ValueError(f"n: must be a positive integer, got {self.n}")
        if self.speed is not None:
            if len(self.speed) != self.n:
                raise ValueError(f"speed: needs n = {self.n} entries, got {len(self.speed)}")
            if any(not s > 0 for s in self.speed):
                raise ValueError("speed: every entry must be positive")
        if self.start is not None and len(self.start) != self.n:
            raise ValueError(f"start: needs n = {self.n} positions, got {len(self.start)}")

    @property
    def speeds(self) -> np.ndarray:
        return np.ones(self.n) if self.speed is None else np.asarray(self.speed, dtype=float)


@dataclass(frozen=True)
class Scenario:
    """A whole coverage scenario file. `objective`: "squared" (E[T^2], the report's, default)
    or "mean" (E[T]): f(x) = x^2 or x in the report's eq. 1 (FORMAT.md)."""

    arena: Arena
    events: list[EventClass]
    fleet: FleetSpec
    objective: Literal["squared", "mean"] = "squared"

    def validate(self) -> None:
        dim, n = self.arena.dim, self.fleet.n
        if not self.events:
            raise ValueError("events: at least one [[events]] table is needed")
        for k, ev in enumerate(self.events):
            if ev.m > n:
                raise ValueError(f"events[{k}].m: must be in 1..n = {n}, got {ev.m}")
            if ev.density == "gaussian":
                if len(ev.mean) != dim:
                    raise ValueError(f"events[{k}].mean: needs {dim} entries, got {len(ev.mean)}")
                if len(ev.sigma) != dim:
                    raise ValueError(f"events[{k}].sigma: needs {dim} entries, got {len(ev.sigma)}")
                if not self.arena.inside(np.asarray(ev.mean)):
                    raise ValueError(f"events[{k}].mean: {ev.mean} is outside the arena")
        if self.fleet.start is not None:
            for i, p in enumerate(self.fleet.start):
                if len(p) != dim:
                    raise ValueError(f"fleet.start[{i}]: needs {dim} entries, got {len(p)}")
                if not self.arena.is_free(np.asarray(p, dtype=float)):
                    raise ValueError(f"fleet.start[{i}]: {p} is outside the arena or inside an obstacle")

    @property
    def levels(self) -> list[int]:
        """Distinct m values, ascending."""
        return sorted({ev.m for ev in self.events})

    def content(self) -> dict:
        """Canonical content that determines the coverage problem (for cache keys; the default
        objective adds nothing, so squared tables keep their keys)."""
        from groundstation.core.schema import to_dict
        out = {"arena": to_dict(self.arena), "events": to_dict(self.events),
               "speed": [float(s) for s in self.fleet.speeds]}
        if self.objective != "squared":
            out["objective"] = self.objective
        return out


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file (FORMAT.md); bad input -> ConfigError."""
    return load(Scenario, read_toml(path), str(path))
