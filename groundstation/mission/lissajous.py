"""The report's individual-system experiments, flown in closed loop (section V, Fig. 11-16).

- `run_lissajous`: N drones on the figure-eight path (Fig. 9 profile). One drone: Fig. 11/12.
  Two: the report's Fig. 13/14 (start at the top and the bottom of the figure, fly it in
  opposite directions, meet head-on); N: evenly spaced starts, alternating directions.
- `run_crossing`: N drones on a circle fly straight through its centre to the opposite side
  (two: head-on, Fig. 13's collision; four: all through one point).
- `compare_methods`: every Appendix C method (and eq. 15's cross-track method) on the
  Lissajous path, optionally around four obstacles as in Fig. 23-28.

`make_fleet(names, starts, clock, seed) -> (world, drivers, mocap)` supplies the drones; the
default is the simulator (`drivers.sim.make_sim_fleet`).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable

import numpy as np

from groundstation.control.config import ControlConfig, Method
from groundstation.control.controller import FleetController
from groundstation.control.estimator import FleetEstimator
from groundstation.control.paths import ReferencePath, lissajous_points, polyline_distance, straight_path
from groundstation.core.arena import Box
from groundstation.loop.clock import SimClock
from groundstation.mission.closed_loop import Loop

FleetFactory = Callable[[list[str], np.ndarray, SimClock, int], tuple]


def sim_fleet(names: list[str], starts: np.ndarray, clock: SimClock, seed: int) -> tuple:
    """The simulator as the fleet (drivers.sim.make_sim_fleet with the default SimConfig)."""
    from drivers.sim import make_sim_fleet  # imported late: the simulator is optional here
    from sim.config import SimConfig

    return make_sim_fleet(names, starts, clock, SimConfig(seed=seed), seed)


@dataclass
class DroneResult:
    name: str
    max_error: float  # m, distance of the flown (mocap) track from the path
    rms_error: float  # m
    time: float  # s from path start to path_done (inf: never)
    nominal_time: float  # s, the path at exactly its speeds


@dataclass
class RunResult:
    drones: list[DroneResult]
    min_distance: float  # m, closest pair of centres during the path phase (inf for one drone)
    obstacle_clearance: float  # m, closest approach to an obstacle box (inf without obstacles)
    paths: list[ReferencePath]
    t: np.ndarray  # (ticks,) s since path start
    track: np.ndarray  # (ticks, n, 3) mocap positions
    error: np.ndarray  # (ticks, n) distance to own path


def _fly(names, starts, paths: list[ReferencePath], cfg: ControlConfig, make_fleet: FleetFactory, seed: int,
         timeout: float, obstacles: list[Box] | None = None, rate: float = 100.0) -> RunResult:
    n = len(names)
    clock = SimClock()
    ground = starts.copy()
    ground[:, 2] = 0.0
    world, drivers, mocap = make_fleet(names, ground, clock, seed)
    ctl = FleetController(n, cfg, obstacles=obstacles)
    est = FleetEstimator(names, cfg, 1.0 / rate)
    loop = Loop(clock, drivers, mocap, ctl, est, rate=rate)
    loop.takeoff(starts)
    k0 = len(loop.trace.t)
    t0 = loop.t
    for i, p in enumerate(paths):
        ctl.set_path(i, p.waypoints, p.speeds)
    done_at = np.full(n, np.inf)

    def stop(e) -> bool:
        d = ctl.path_done()
        done_at[d & ~np.isfinite(done_at)] = loop.t - t0
        return bool(d.all())

    loop.run_until(stop, timeout)
    a = loop.trace.arrays()
    track = a["position"][k0:]
    track = _fill_gaps(track, a["estimate"][k0:])
    err = np.stack([polyline_distance(track[:, i], paths[i].waypoints) for i in range(n)], axis=1)
    results = [DroneResult(names[i], float(err[:, i].max()), float(np.sqrt(np.mean(err[:, i] ** 2))),
                           float(done_at[i]), paths[i].nominal_time()) for i in range(n)]
    min_d = np.inf
    if n > 1:
        d = np.linalg.norm(track[:, :, None] - track[:, None], axis=-1) + np.eye(n) * 1e9
        min_d = float(d.min())
    clearance = np.inf
    if obstacles:
        clearance = float(min(_box_distance(track.reshape(-1, 3), b).min() for b in obstacles))
    return RunResult(results, min_d, clearance, paths, a["t"][k0:] - t0, track, err)


def _fill_gaps(track: np.ndarray, estimate: np.ndarray) -> np.ndarray:
    """Ticks without a new mocap frame take the estimate (so metrics have no holes)."""
    return np.where(np.isfinite(track), track, estimate)


def _box_distance(p: np.ndarray, box: Box) -> np.ndarray:
    lo, hi = np.asarray(box.min, float), np.asarray(box.max, float)
    q = p[:, : len(lo)]
    d = np.maximum(np.maximum(lo - q, q - hi), 0.0)
    return np.linalg.norm(d, axis=1)


def lissajous_paths(n: int, cfg: ControlConfig, centre=(2.0, 2.0, 1.0), a: float = 1.0, b: float = 1.0,
                    n_points: int = 150, laps: int = 1) -> list[ReferencePath]:
    """N copies of the figure eight: starts evenly spaced in phase, even drones clockwise, odd counter."""
    base = lissajous_points(n_points, a, b, centre, laps)
    loop_pts = base[:-1]  # the closing point is re-added after the phase shift
    paths = []
    for k in range(n):
        shift = (k * (n_points - 1)) // max(n, 1)
        rolled = np.roll(loop_pts, -shift, axis=0)
        w = np.vstack((rolled, rolled[:1]))
        if k % 2 == 1:
            w = w[::-1]
        paths.append(ReferencePath.with_profile(w, cfg.profile))
    return paths


def run_lissajous(n: int = 1, cfg: ControlConfig | None = None, make_fleet: FleetFactory = sim_fleet,
                  seed: int = 0, centre=(2.0, 2.0, 1.0), a: float = 1.0, b: float = 1.0, laps: int = 1,
                  obstacles: list[Box] | None = None, timeout: float = 200.0) -> RunResult:
    """Fly the figure eight with N drones and measure the cross-track error (Fig. 11-16)."""
    cfg = cfg or ControlConfig()
    paths = lissajous_paths(n, cfg, centre, a, b, laps=laps)
    names = [f"cf{i + 1}" for i in range(n)]
    starts = np.array([p.waypoints[0] for p in paths])
    return _fly(names, starts, paths, cfg, make_fleet, seed, timeout, obstacles)


def run_crossing(n: int = 2, cfg: ControlConfig | None = None, make_fleet: FleetFactory = sim_fleet,
                 seed: int = 0, centre=(2.0, 2.0, 1.0), radius: float = 1.5, speed: float = 0.4,
                 timeout: float = 60.0) -> RunResult:
    """N drones on a circle fly through its centre to the opposite point (2: head-on)."""
    cfg = cfg or ControlConfig()
    c = np.asarray(centre, float)
    ang = np.arange(n) * 2 * np.pi / n
    starts = c + radius * np.stack((np.cos(ang), np.sin(ang), np.zeros(n)), axis=1)
    paths = [straight_path(s, 2 * c - s, speed) for s in starts]
    names = [f"cf{i + 1}" for i in range(n)]
    return _fly(names, starts, paths, cfg, make_fleet, seed, timeout)


def lissajous_obstacles(centre=(2.0, 2.0), a: float = 1.0, b: float = 1.0, half: float | None = None) -> list[Box]:
    """Four boxes tucked inside the four sharp corners of the figure eight (cf. Fig. 23-28).

    For a = b = 1 each box is 6.3 cm from the path: a drone that follows the path within
    ~2 cm passes them, one that cuts the corner (Appendix C's large radii) hits them.
    """
    cx, cy = centre
    half = 0.07 * min(a, b) if half is None else half
    boxes = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            x, y = cx + sx * 0.80 * a, cy + sy * 0.66 * b
            boxes.append(Box([x - half, y - half], [x + half, y + half]))
    return boxes


def compare_methods(methods: list[Method], cfg: ControlConfig | None = None, make_fleet: FleetFactory = sim_fleet,
                    seed: int = 0, obstacles: bool = True, timeout: float = 120.0, a: float = 1.0,
                    b: float = 1.0) -> dict[str, RunResult]:
    """One drone on the figure eight per method; returns {method: RunResult}."""
    cfg = cfg or ControlConfig()
    boxes = lissajous_obstacles((2.0, 2.0), a, b) if obstacles else None
    out: dict[str, RunResult] = {}
    for m in methods:
        out[m] = run_lissajous(1, dataclasses.replace(cfg, path_method=m), make_fleet, seed, a=a, b=b,
                               obstacles=boxes, timeout=timeout)
    return out


def plot_run(result: RunResult, directory, title: str = "lissajous", obstacles: list[Box] | None = None) -> list:
    """PNG plots like Fig. 11-16: path vs flown track (x-y) and cross-track error vs time."""
    import matplotlib

    matplotlib.use("Agg")
    from pathlib import Path as FsPath

    import matplotlib.pyplot as plt

    d = FsPath(directory)
    d.mkdir(parents=True, exist_ok=True)
    files = []
    fig, ax = plt.subplots(figsize=(6, 6))
    for box in obstacles or []:
        ax.add_patch(plt.Rectangle((box.min[0], box.min[1]), box.max[0] - box.min[0], box.max[1] - box.min[1], color="0.7"))
    for i, r in enumerate(result.drones):
        w = result.paths[i].waypoints
        ax.plot(w[:, 0], w[:, 1], "k--", lw=0.8, label="path" if i == 0 else None)
        ax.plot(result.track[:, i, 0], result.track[:, i, 1], lw=1.2, label=f"{r.name} flown")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"{title}: path and flown track")
    files.append(d / f"{title}_path.png")
    fig.savefig(files[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for i, r in enumerate(result.drones):
        ax.plot(result.t, 100 * result.error[:, i], lw=1.0, label=f"{r.name}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("cross-track error (cm)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{title}: cross-track error")
    files.append(d / f"{title}_error.png")
    fig.savefig(files[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)
    return files
