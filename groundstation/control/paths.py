"""Paths for the individual system: waypoints with a desired speed per segment (report IV-C2).

A `ReferencePath` is P = (x_i, v_i): N waypoints (N, 3) and N-1 segment speeds (m/s). The report's
test path is a Lissajous figure eight (`lissajous_path`), 150 points (section V-B),
starting at the top (x = 0, y = b) and moving clockwise (Fig. 11).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.control.config import ProfileConfig
from groundstation.control.profile import segment_speeds


@dataclass(frozen=True)
class ReferencePath:
    """Waypoints (k, 3) m and segment speeds (k-1,) m/s."""

    waypoints: np.ndarray
    speeds: np.ndarray

    def __post_init__(self) -> None:
        w = np.asarray(self.waypoints, dtype=float)
        s = np.asarray(self.speeds, dtype=float)
        if w.ndim != 2 or w.shape[1] != 3 or len(w) < 2:
            raise ValueError(f"waypoints: need shape (k>=2, 3), got {w.shape}")
        if s.shape != (len(w) - 1,):
            raise ValueError(f"speeds: need shape ({len(w) - 1},), got {s.shape}")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(s)) and np.all(s > 0)):
            raise ValueError("waypoints and speeds must be finite, speeds > 0")
        object.__setattr__(self, "waypoints", w)
        object.__setattr__(self, "speeds", s)

    @classmethod
    def with_profile(cls, waypoints: np.ndarray, profile: ProfileConfig) -> "ReferencePath":
        """Speeds from the curvature profile (eq. 16)."""
        w = np.asarray(waypoints, dtype=float)
        return cls(w, segment_speeds(w, profile))

    @property
    def length(self) -> float:
        return float(np.sum(np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1)))

    def nominal_time(self) -> float:
        """Time to fly the path at exactly the segment speeds (s)."""
        seg = np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1)
        return float(np.sum(seg / self.speeds))


def lissajous_points(n_points: int = 150, a: float = 1.0, b: float = 1.0,
                     centre: tuple[float, float, float] = (0.0, 0.0, 1.0), laps: int = 1) -> np.ndarray:
    """The report's figure eight x = a sin 2s, y = b cos s (s in [0, 2 pi * laps]), at height centre z."""
    if n_points < 3 or laps < 1:
        raise ValueError("lissajous: need n_points >= 3 and laps >= 1")
    s = np.linspace(0.0, 2.0 * np.pi * laps, (n_points - 1) * laps + 1)
    cx, cy, cz = centre
    return np.stack((cx + a * np.sin(2 * s), cy + b * np.cos(s), np.full_like(s, cz)), axis=1)


def lissajous_path(profile: ProfileConfig, n_points: int = 150, a: float = 1.0, b: float = 1.0,
                   centre: tuple[float, float, float] = (0.0, 0.0, 1.0), laps: int = 1) -> ReferencePath:
    """Lissajous figure eight with the curvature velocity profile (Fig. 9)."""
    return ReferencePath.with_profile(lissajous_points(n_points, a, b, centre, laps), profile)


def straight_path(start: np.ndarray, goal: np.ndarray, speed: float, spacing: float = 0.1) -> ReferencePath:
    """Straight line from start to goal, waypoints every `spacing` m, constant speed."""
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    n = max(2, int(np.ceil(np.linalg.norm(goal - start) / spacing)) + 1)
    w = start + np.linspace(0.0, 1.0, n)[:, None] * (goal - start)
    return ReferencePath(w, np.full(n - 1, float(speed)))


def polyline_distance(points: np.ndarray, waypoints: np.ndarray) -> np.ndarray:
    """Distance (m) of each point (m, 3) to the polyline `waypoints` (k, 3): the flown error."""
    p = np.asarray(points, float)[:, None, :]
    a = np.asarray(waypoints, float)[:-1][None]
    d = np.asarray(waypoints, float)[1:][None] - a
    L2 = np.maximum(np.sum(d * d, axis=-1), 1e-18)
    t = np.clip(np.sum((p - a) * d, axis=-1) / L2, 0.0, 1.0)
    foot = a + t[..., None] * d
    return np.min(np.linalg.norm(p - foot, axis=-1), axis=1)
