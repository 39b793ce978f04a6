"""PNG figures of a recorded run, for reports: paths over the arena, cross-track error, event waiting times.

`load_run(recording) -> Run` reads an MCAP recording (truncated ones too) into arrays per
drone; `write_plots(run, out_dir, arena=None) -> [png paths]` draws

    paths.png              flown tracks over the arena (obstacles, regions Z^1 if recorded, events by status)
    cross_track_error.png  |e_ct| (cm) of each drone over time while airborne (path following, report IV-C)
    waiting_times.png      waiting time of each event, arrival to the m-th UAV's arrival (report eq. 2)
    battery.png            battery voltage of each drone over time

The arena comes from the recording's `<prefix>/group/arena` messages, else from a station
config (`arena=`), else the box around the tracks.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from groundstation.bus.regions import ArenaMap, Regions
from groundstation.core.errors import UserError
from groundstation.recording.reader import read_messages

AIRBORNE = {"taking_off", "hovering", "flying", "landing"}


@dataclass
class Track:
    t: list[float] = field(default_factory=list)
    xyz: list[list[float]] = field(default_factory=list)


@dataclass
class StateSeries:
    t: list[float] = field(default_factory=list)
    cte: list[float] = field(default_factory=list)
    battery: list[float] = field(default_factory=list)
    airborne: list[bool] = field(default_factory=list)


@dataclass
class Run:
    """Everything the figures need, per drone name (lists; `arrays()` turns them into numpy)."""

    tracks: dict[str, Track] = field(default_factory=dict)
    states: dict[str, StateSeries] = field(default_factory=dict)
    events: dict[str, dict] = field(default_factory=dict)  # id -> last EventStatus as a dict
    arena: ArenaMap | None = None
    regions: Regions | None = None
    messages: int = 0


def load_run(path: str | Path) -> Run:
    """Read the messages the figures use; anything else (and malformed JSON) is skipped."""
    run = Run()
    for _, _, payload in read_messages(path):
        run.messages += 1
        try:
            d = json.loads(payload)
        except (ValueError, UnicodeDecodeError):
            continue
        kind = d.get("type") if isinstance(d, dict) else None
        try:
            if kind == "gs.DronePose":
                tr = run.tracks.setdefault(d["name"], Track())
                tr.t.append(float(d["t"]))
                tr.xyz.append([float(v) for v in d["position"]][:3])
            elif kind == "gs.DroneState":
                s = run.states.setdefault(d["name"], StateSeries())
                s.t.append(float(d["t"]))
                s.cte.append(float(d.get("cross_track_error", 0.0)))
                s.battery.append(float(d["battery_v"]))
                s.airborne.append(d["state"] in AIRBORNE)
            elif kind == "gs.EventStatus":
                run.events[str(d["id"])] = d
            elif kind == "gs.Arena":
                run.arena = ArenaMap(**{k: v for k, v in d.items() if k not in ("type", "v")})
            elif kind == "gs.Regions":
                run.regions = Regions(**{k: v for k, v in d.items() if k not in ("type", "v")})
        except (KeyError, TypeError, ValueError):
            continue
    if not run.tracks and not run.events:
        raise UserError(f"{path}: no drone poses or events in this recording")
    return run


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _colour(k: int):
    return f"C{k % 10}"


def plot_paths(run: Run, out: Path, arena: ArenaMap | None = None, dpi: int = 120) -> Path:
    plt = _pyplot()
    from matplotlib.patches import Rectangle

    a = run.arena or arena
    fig, ax = plt.subplots(figsize=(7, 7))
    names = sorted(run.tracks)
    if a is not None:
        w, h = a.size[0], a.size[1]
        ax.add_patch(Rectangle((0, 0), w, h, fill=False, lw=1.5, color="k"))
        if run.regions is not None:
            z1 = run.regions.grid("z1").astype(float)
            z1[z1 < 0] = np.nan
            nx, ny = z1.shape
            res = run.regions.resolution
            ax.imshow(z1.T, origin="lower", extent=(0, nx * res, 0, ny * res), cmap="tab10", vmin=0, vmax=9,
                      alpha=0.18, interpolation="nearest")
        for lo, hi in a.obstacles:
            ax.add_patch(Rectangle((lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1], color="0.3"))
        ax.set_xlim(-0.1, w + 0.1)
        ax.set_ylim(-0.1, h + 0.1)
    for k, name in enumerate(names):
        xyz = np.asarray(run.tracks[name].xyz)
        ax.plot(xyz[:, 0], xyz[:, 1], color=_colour(k), lw=1.2, label=name)
        ax.plot(xyz[0, 0], xyz[0, 1], "o", color=_colour(k), ms=5)
        ax.plot(xyz[-1, 0], xyz[-1, 1], "s", color=_colour(k), ms=5)
    status_style = {"done": ("g", "o"), "failed": ("k", "x")}
    for ev in run.events.values():
        c, mk = status_style.get(ev["status"], ("orange", "D"))
        ax.plot(ev["position"][0], ev["position"][1], mk, color=c, ms=7 if ev["m"] == 1 else 10, mfc="none", mew=1.5)
        ax.annotate(str(ev["id"]), (ev["position"][0], ev["position"][1]), fontsize=7, xytext=(4, 4),
                    textcoords="offset points")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("flown paths (o start, square end); events: green done, x failed, size = m")
    if names:
        ax.legend(loc="upper right", fontsize=8)
    p = out / "paths.png"
    fig.savefig(p, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return p


def plot_series(run: Run, out: Path, field_name: str, scale: float, ylabel: str, filename: str,
                airborne_only: bool, dpi: int = 120) -> Path:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 3.5))
    for k, name in enumerate(sorted(run.states)):
        s = run.states[name]
        t = np.asarray(s.t)
        v = np.asarray(getattr(s, field_name), dtype=float) * scale
        if airborne_only:
            v = np.where(np.asarray(s.airborne), np.abs(v), np.nan)
        ax.plot(t, v, color=_colour(k), lw=1.0, label=name)
    ax.set_xlabel("station time (s)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    if run.states:
        ax.legend(loc="upper right", fontsize=8, ncol=min(len(run.states), 6))
    p = out / filename
    fig.savefig(p, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return p


def waiting_times(run: Run) -> tuple[list[str], np.ndarray, np.ndarray, list[str]]:
    """(ids in arrival order, waiting time s (nan if unknown), m, status) of every event."""
    evs = sorted(run.events.values(), key=lambda e: (float(e.get("arrival", 0.0)), str(e["id"])))
    w = np.array([e["waiting_time"] if e.get("waiting_time", -1) >= 0 else np.nan for e in evs], dtype=float)
    return [str(e["id"]) for e in evs], w, np.array([int(e["m"]) for e in evs]), [e["status"] for e in evs]


def plot_waiting(run: Run, out: Path, dpi: int = 120) -> Path:
    plt = _pyplot()
    ids, w, m, status = waiting_times(run)
    fig, ax = plt.subplots(figsize=(9, 3.5))
    x = np.arange(len(ids))
    if len(ids):
        ax.bar(x, np.nan_to_num(w), color=[_colour(int(k) - 1) for k in m])
        for xi, (wi, st) in enumerate(zip(w, status)):
            if np.isnan(wi):
                ax.text(xi, 0, st, rotation=90, ha="center", va="bottom", fontsize=7)
        ax.set_xticks(x, ids, rotation=90 if len(ids) > 20 else 0, fontsize=7)
        from matplotlib.patches import Patch
        handles = [Patch(color=_colour(k - 1), label=f"m = {k}") for k in sorted(set(m.tolist()))]
        known = w[~np.isnan(w)]
        if known.size:
            handles.append(ax.axhline(known.mean(), color="k", ls="--", lw=1, label=f"mean {known.mean():.2f} s"))
        ax.legend(handles=handles, fontsize=8)
    ax.set_xlabel("event, in arrival order")
    ax.set_ylabel("waiting time (s)")
    ax.set_title("waiting time of each event: arrival to the m-th UAV's arrival")
    ax.grid(alpha=0.3, axis="y")
    p = out / "waiting_times.png"
    fig.savefig(p, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return p


def write_plots(run: Run, out_dir: str | Path, arena: ArenaMap | None = None, dpi: int = 120) -> list[Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [plot_paths(run, out, arena, dpi),
            plot_series(run, out, "cte", 100.0, "|cross-track error| (cm), airborne", "cross_track_error.png", True, dpi),
            plot_waiting(run, out, dpi),
            plot_series(run, out, "battery", 1.0, "battery (V)", "battery.png", False, dpi)]
