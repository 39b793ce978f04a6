"""`groundstation pathfollow-compare`: every Appendix C method on the figure eight, one table."""
from __future__ import annotations

import argparse
import dataclasses
from typing import cast

from groundstation.core.errors import UserError

NAME = "pathfollow-compare"
HELP = "compare the path-following methods (eq. 15 and Appendix C) on the Lissajous path in simulation"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--methods", default="all", help="comma-separated methods, or 'all'")
    p.add_argument("--mode", choices=("position", "velocity", "onboard"), default=None)
    p.add_argument("--config", default=None, help="station config whose [control] table is used")
    p.add_argument("--no-obstacles", action="store_true", help="fly without the four boxes of Appendix C")
    p.add_argument("--size", type=float, nargs=2, default=(1.0, 1.0), metavar=("A", "B"),
                   help="figure eight x = A sin 2s, y = B cos s (m); obstacles scale with it")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--plot", default=None, metavar="DIR", help="write PNG plots per method into DIR")


def format_table(results: dict, obstacles: bool) -> list[str]:
    """Markdown table: method, max / RMS cross-track error, time to finish, obstacle clearance."""
    head = "| method | max error (cm) | RMS error (cm) | time to finish (s) |"
    sep = "|---|---:|---:|---:|"
    if obstacles:
        head += " closest to obstacle (cm) |"
        sep += "---:|"
    lines = [head, sep]
    for m, r in results.items():
        d = r.drones[0]
        t = f"{d.time:.1f}" if d.time != float("inf") else "did not finish"
        row = f"| {m} | {100 * d.max_error:.1f} | {100 * d.rms_error:.1f} | {t} |"
        if obstacles:
            c = r.obstacle_clearance
            row += f" {100 * c:.1f} |" if c > 0 else " hit |"
        lines.append(row)
    return lines


def run(args: argparse.Namespace) -> int:
    from groundstation.app.commands.lissajous import control_config
    from groundstation.control.config import METHODS, Method
    from groundstation.mission import lissajous as L

    methods: list[str] = list(METHODS) if args.methods == "all" else [m.strip() for m in args.methods.split(",") if m.strip()]
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise UserError(f"--methods: unknown {', '.join(bad) or '(none)'}; choose from {', '.join(METHODS)}")
    if min(args.size) <= 0.2 or max(args.size) > 5:
        raise UserError(f"--size: A and B must be within 0.2..5 m, got {args.size}")
    cfg = control_config(args.config)
    if args.mode:
        cfg = dataclasses.replace(cfg, mode=args.mode)
    obstacles = not args.no_obstacles
    a, b = args.size
    checked = cast(list[Method], methods)  # every name is one of METHODS (checked above)
    results = L.compare_methods(checked, cfg, seed=args.seed, obstacles=obstacles, a=a, b=b)
    print(f"path following on the Lissajous figure eight ({'four obstacles' if obstacles else 'no obstacles'}), "
          f"mode {cfg.mode}, follow radius {cfg.follow_radius:g} m, c_error {cfg.c_error:g} m")
    for line in format_table(results, obstacles):
        print(line)
    if args.plot:
        boxes = L.lissajous_obstacles((2.0, 2.0), a, b) if obstacles else None
        for m, r in results.items():
            for f in L.plot_run(r, args.plot, f"compare_{m}", boxes):
                print(f"wrote {f}")
    return 0
