"""PNG of a mission like the report's Fig. 17: regions of the final coverage, flown tracks,
events by class and outcome (matplotlib, Agg backend)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from groundstation.coverage import ranks  # noqa: E402

MARKERS = {1: "o", 2: "s", 3: "^"}  # event class m -> marker (others: diamonds)


def plot_mission(path: str | Path, group, names: list[str], tracks: np.ndarray, title: str = "") -> Path:
    """Write the figure; `tracks` (samples, n, 3) ground-truth positions."""
    arena = group.fleet.cfg.arena
    problem = group.table.problem
    speeds = group.speeds
    targets = group.table.positions_for(speeds)
    r = ranks(problem, targets, speeds)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.6))
    cmap = plt.get_cmap("tab10")
    extent = (0, arena.size[0], 0, arena.size[1])
    for ax, level, label in ((axes[0], 0, "$Z_i^1$: region of the closest UAV"),
                             (axes[1], 1, "$Z_i^2$: region of the second closest UAV")):
        grid = np.full(arena.free_mask.size, np.nan)
        if r.shape[1] > level:
            grid[arena.free_mask.ravel()] = r[:, level]
        ax.imshow(grid.reshape(arena.shape).T, origin="lower", extent=extent, cmap=cmap, vmin=0, vmax=9,
                  alpha=0.35, interpolation="nearest")
        for box in arena.obstacles:
            ax.add_patch(Rectangle(box.min[:2], box.max[0] - box.min[0], box.max[1] - box.min[1], color="0.25"))
        if len(tracks):
            for i, name in enumerate(names):
                ax.plot(tracks[:, i, 0], tracks[:, i, 1], "-", lw=0.9, color=cmap(i % 10), label=name)
        ax.plot(targets[:, 0], targets[:, 1], "k*", ms=11, label="coverage targets (all UAVs free)")
        for ev in group.events.values():
            ok = ev.status.value == "done"
            ax.plot(ev.position[0], ev.position[1], MARKERS.get(ev.m, "D"), ms=7, mfc="none" if ok else "red", mec="k")
        ax.set_xlim(0, arena.size[0])
        ax.set_ylim(0, arena.size[1])
        ax.set_aspect("equal")
        ax.set_title(label)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    from matplotlib.lines import Line2D

    handles, labels = axes[0].get_legend_handles_labels()  # tracks (one colour per UAV) and the coverage targets
    classes = sorted({ev.m for ev in group.events.values()}) or [1]
    for m in classes:
        handles.append(Line2D([], [], ls="", marker=MARKERS.get(m, "D"), mfc="none", mec="k", ms=7))
        labels.append(f"event, m = {m} (served)")
    handles.append(Line2D([], [], ls="", marker="o", mfc="red", mec="k", ms=7))
    labels.append("event not served")
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 6), fontsize=8, frameon=False)
    fig.suptitle(title or "mission: regions of the optimal coverage, flown tracks and events")
    fig.tight_layout(rect=(0, 0.09, 1, 1))
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
