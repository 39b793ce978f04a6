"""Flight statistics accumulated tick by tick (distance, separation, cross-track error)."""
from __future__ import annotations

import numpy as np


class FlightLog:
    """Vectorised running statistics over the fleet; feed it positions every tick."""

    def __init__(self, names: list[str]) -> None:
        self.names = names
        n = len(names)
        self.distance = np.zeros(n)
        self.max_cte = np.zeros(n)
        self.sq_cte = np.zeros(n)
        self.samples = np.zeros(n, dtype=int)
        self.min_separation = np.inf
        self.min_pair: tuple[str, str] | None = None
        self._last: np.ndarray | None = None
        self.flight_time = 0.0

    def update(self, dt: float, positions: np.ndarray, airborne: np.ndarray, cross_track: np.ndarray) -> None:
        p = np.asarray(positions, dtype=float)
        if self._last is not None:
            step = np.linalg.norm(p - self._last, axis=1)
            self.distance += np.where(airborne, step, 0.0)
        self._last = p.copy()
        cte = np.abs(np.asarray(cross_track, dtype=float))
        self.max_cte = np.maximum(self.max_cte, np.where(airborne, cte, 0.0))
        self.sq_cte += np.where(airborne, cte * cte, 0.0)
        self.samples += airborne.astype(int)
        if airborne.any():
            self.flight_time += dt
        idx = np.flatnonzero(airborne)
        if len(idx) >= 2:
            q = p[idx]
            d = np.linalg.norm(q[:, None, :] - q[None, :, :], axis=-1)
            d[np.diag_indices(len(idx))] = np.inf
            k = np.unravel_index(np.argmin(d), d.shape)
            if d[k] < self.min_separation:
                self.min_separation = float(d[k])
                self.min_pair = (self.names[idx[k[0]]], self.names[idx[k[1]]])

    @property
    def rms_cte(self) -> np.ndarray:
        return np.sqrt(self.sq_cte / np.maximum(self.samples, 1))
