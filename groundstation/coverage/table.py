"""Precomputed optimal configurations for every number of free UAVs (report section V-D).

`CoverageTable(scenario)` holds, per multiset of free UAVs' speeds (k = 1..n of them), the
optimal positions for the scenario's arena and event classes. With k UAVs an event class
needing m > k UAVs is clamped to m = k: it waits for the last (k-th) available UAV, the
best the k can do while the others are busy. All speeds equal: every k is computed up
front (tqdm progress on stderr); mixed speeds: each multiset on first use. Results are
cached on disk in `cache_dir` (default ~/.cache/groundstation/coverage/) under a key that
hashes the scenario's content (arena, events, speeds) with the method and its version.
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
from collections import Counter
from itertools import product
from pathlib import Path

import numpy as np
from tqdm import tqdm

from groundstation.core.errors import UserError
from groundstation.coverage.cost import CoverageProblem
from groundstation.coverage.optimise import optimise
from groundstation.coverage.scenario import Scenario

METHOD_VERSION = "coverage-1"
DEFAULT_CACHE = Path("~/.cache/groundstation/coverage")


def _speed_key(speeds) -> tuple[float, ...]:
    return tuple(sorted(round(float(s), 9) for s in speeds))


class CoverageTable:
    """Optimal positions per multiset of free UAVs' speeds, cached on disk."""

    def __init__(self, scenario: Scenario, method: str = "fast", restarts: int | None = None,
                 seed: int = 0, cache_dir: str | Path | None = None, progress: bool = True,
                 problem: CoverageProblem | None = None, precompute: bool = True):
        self.scenario = scenario
        self.method, self.restarts, self.seed, self.progress = method, restarts, seed, progress
        self.problem = problem or CoverageProblem.from_scenario(scenario)
        content = {"scenario": scenario.content(), "method": method, "restarts": restarts,
                   "seed": seed, "version": METHOD_VERSION}
        self.key = hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()[:24]
        self.path = Path(cache_dir or DEFAULT_CACHE).expanduser() / f"{self.key}.json"
        self.entries: dict[tuple[float, ...], dict] = {}
        self._load()
        speeds = scenario.fleet.speeds
        if precompute and np.all(speeds == speeds[0]):
            self.build([_speed_key(speeds[:k]) for k in range(1, len(speeds) + 1)])

    # ---- lookups ------------------------------------------------------------------------
    def positions_for(self, speeds) -> np.ndarray:
        """(k, dim) optimal positions; row r is for the UAV with speed speeds[r]."""
        speeds = np.asarray(speeds, dtype=float).reshape(-1)
        if not 1 <= len(speeds) <= self.scenario.fleet.n:
            raise UserError(f"coverage table: need 1..{self.scenario.fleet.n} speeds, got {len(speeds)}")
        if np.any(~np.isfinite(speeds) | (speeds <= 0)):
            raise UserError("coverage table: speeds must be positive")
        key = _speed_key(speeds)
        if key not in self.entries:
            self.build([key])
        stored = np.asarray(self.entries[key]["positions"], dtype=float)
        out = np.empty_like(stored)
        out[np.argsort(speeds, kind="stable")] = stored        # sorted(speeds)[r] <- stored[r]
        return out

    def cost_for(self, speeds) -> float:
        self.positions_for(speeds)
        return float(self.entries[_speed_key(speeds)]["cost"])

    def sub_multisets(self) -> list[tuple[float, ...]]:
        """Every multiset of the fleet's speeds with 1..n members."""
        counts = Counter(_speed_key(self.scenario.fleet.speeds))
        vals = sorted(counts)
        keys = []
        for take in product(*[range(counts[v] + 1) for v in vals]):
            key = tuple(v for v, t in zip(vals, take) for _ in range(t))
            if key:
                keys.append(key)
        return sorted(keys, key=lambda k: (len(k), k))

    # ---- computation ----------------------------------------------------------------------
    def build(self, keys) -> None:
        """Compute and cache the missing entries among `keys` (progress bar on stderr)."""
        todo = [k for k in keys if k not in self.entries]
        if not todo:
            return
        bar = tqdm(todo, desc="coverage table", unit="config", file=sys.stderr,
                   disable=not self.progress, leave=False)
        for key in bar:
            prob = self.problem.for_fleet_size(len(key))
            res = optimise(prob, np.asarray(key), method=self.method, restarts=self.restarts, seed=self.seed)
            self.entries[key] = {"positions": res.positions.tolist(), "cost": res.cost}
            self._save()

    def _load(self) -> None:
        try:
            data = json.loads(self.path.read_text())
        except (OSError, ValueError):
            return
        try:
            if data.get("key") != self.key:
                return
            for item in data["entries"]:
                key = _speed_key(item["speeds"])
                pos = np.asarray(item["positions"], dtype=float)
                if pos.shape == (len(key), self.problem.dim):
                    self.entries[key] = {"positions": pos.tolist(), "cost": float(item["cost"])}
        except (AttributeError, KeyError, TypeError, ValueError):
            self.entries.clear()           # a damaged cache file is recomputed, not trusted

    def _save(self) -> None:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_suffix(f".tmp{os.getpid()}")
            items = [{"speeds": list(k), **v} for k, v in sorted(self.entries.items())]
            tmp.write_text(json.dumps({"key": self.key, "entries": items}))
            os.replace(tmp, self.path)
        except OSError as exc:
            raise UserError(f"coverage table: cannot write cache {self.path}: {exc.strerror or exc}") from None
