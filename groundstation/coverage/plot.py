"""Figures like the report's Fig. 3 / Fig. 4: (a) density, obstacles, optimisation paths;
(b) the regions Z_i^1; (c) the regions Z_i^2 (matplotlib, Agg backend, written to a file).
2-D is drawn as maps; 1-D as strips; 3-D as the horizontal slice at the UAVs' mean height.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from groundstation.core.errors import UserError  # noqa: E402
from groundstation.coverage.cost import CoverageProblem, ranks  # noqa: E402
from groundstation.coverage.result import CoverageResult  # noqa: E402


def check_plot_path(path: str | Path) -> None:
    """Fail early (UserError) when the figure could not be written: folder or format."""
    p = Path(path)
    if not p.parent.is_dir():
        raise UserError(f"--plot: folder {p.parent} does not exist")
    kinds = plt.figure().canvas.get_supported_filetypes()
    plt.close("all")
    if p.suffix.lstrip(".").lower() not in kinds:
        raise UserError(f"--plot: unknown figure format {p.suffix!r} (use one of {', '.join(sorted(kinds))})")


def _title(title: str) -> str:
    """A figure title never carries a machine path: a scenario file is named by its stem."""
    if "/" in title or title.endswith((".toml", ".json")):
        return Path(title).stem
    return title


def _grid(problem: CoverageProblem, values: np.ndarray) -> np.ndarray:
    """Scatter per-free-cell values onto the full grid (NaN in obstacles)."""
    full = np.full(problem.arena.free_mask.size, np.nan)
    full[problem.arena.free_mask.ravel()] = values
    return full.reshape(problem.arena.shape)


def plot_result(problem: CoverageProblem, result: CoverageResult, speeds, path: str | Path,
                title: str = "") -> None:
    """Write the three-panel figure for `result` to `path` (png, pdf, svg...)."""
    P = result.positions
    n = len(P)
    rk = ranks(problem, P, speeds)
    dens = problem.weights.sum(axis=0) / problem.arena.cell_volume
    panels: list[tuple[str, np.ndarray, int | None]] = [("(a) event density and optimiser paths", dens, None)]
    panels.append(("(b) $Z_i^1$: closest UAV", rk[:, 0].astype(float), n))
    if rk.shape[1] >= 2:
        panels.append(("(c) $Z_i^2$: second closest UAV", rk[:, 1].astype(float), n))
    base = plt.get_cmap("tab10" if n <= 10 else "tab20")
    assert isinstance(base, ListedColormap)  # tab10 / tab20 are listed colour maps
    cmap = ListedColormap(np.asarray(base.colors)[:max(n, 1)])
    dim = problem.dim
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.4 if dim > 1 else 2.2),
                             squeeze=False)
    size = problem.arena.size
    if dim == 3:
        zs = problem.arena.axes[2]
        layer = int(np.argmin(np.abs(zs - P[:, 2].mean())))
    unit = {1: "1/m", 2: "1/m$^2$", 3: "1/m$^3$"}[dim]
    speeds = np.broadcast_to(np.asarray(speeds, dtype=float), (n,))
    for ax, (name, vals, ncol) in zip(axes[0], panels):
        grid = _grid(problem, vals)
        kw = dict(cmap=cmap, vmin=-0.5, vmax=ncol - 0.5) if ncol else dict(cmap="viridis")
        if dim == 1:
            im = ax.imshow(grid[None, :], extent=(0, size[0], 0, 1), aspect="auto", origin="lower",
                           interpolation="nearest", **kw)
        else:
            img = grid if dim == 2 else grid[:, :, layer]
            im = ax.imshow(img.T, extent=(0, size[0], 0, size[1]), origin="lower",
                           interpolation="nearest", **kw)
        if ncol is None:  # the density's scale: event probability per unit of arena
            fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label=f"event density ({unit})")
            for box in problem.arena.obstacles:
                if dim == 3 and not box.min[2] <= zs[layer] <= box.max[2]:
                    continue
                ax.add_patch(Rectangle((box.min[0], box.min[1]), box.max[0] - box.min[0], box.max[1] - box.min[1],
                                       facecolor="0.3", edgecolor="k"))
        ys = (lambda a: np.full(a.shape[0], 0.5)) if dim == 1 else (lambda a: a[:, 1])
        if ncol is None:
            for i in range(n):
                track = result.history[:, i]
                ax.plot(track[:, 0], ys(track), "w--", lw=1)
        for i in range(n):
            ax.scatter(P[i:i + 1, 0], ys(P[i:i + 1]), color=cmap(i), edgecolors="k", s=60, zorder=3,
                       label=f"UAV {i}, {speeds[i]:g} m/s")
            ax.annotate(str(i), (P[i, 0], ys(P[i:i + 1])[0]), xytext=(4, 4), textcoords="offset points",
                        color="w", fontsize=8)
        ax.set_title(name)
        ax.set_xlim(0, size[0])
        ax.set_xlabel("x (m)")
        if dim > 1:
            ax.set_ylim(0, size[1])
            ax.set_ylabel("y (m)")
        else:
            ax.set_yticks([])
    # one legend for the figure: which colour is which UAV, and each UAV's speed
    handles, labels = axes[0][0].get_legend_handles_labels()
    if result.history is not None and len(result.history) and n:
        from matplotlib.lines import Line2D

        handles.append(Line2D([], [], color="0.45", ls="--", lw=1))
        labels.append("optimiser paths (white dashes in (a))")
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 6), fontsize=8, frameon=False)
    suffix = f" (slice z = {zs[layer]:.2f} m)" if dim == 3 else ""
    fig.suptitle(f"{_title(title)}  J = {result.cost:.4g} s$^2$ [{result.method}]{suffix}".strip())
    fig.tight_layout(rect=(0, 0.08 if dim > 1 else 0.18, 1, 1))
    try:
        fig.savefig(path, dpi=110)
    except (OSError, ValueError) as exc:
        raise UserError(f"--plot: cannot write {path}: {exc}") from None
    finally:
        plt.close(fig)
