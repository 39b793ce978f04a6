"""`groundstation lissajous`: fly the report's figure eight in the simulator (Fig. 11-16)."""
from __future__ import annotations

import argparse
import dataclasses

from groundstation.core.errors import UserError

NAME = "lissajous"
HELP = "fly the report's Lissajous figure eight in simulation; print max/RMS cross-track error, write plots"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from groundstation.control.config import METHODS

    p.add_argument("--drones", type=int, default=1, help="number of drones (2: the report's head-on Fig. 13)")
    p.add_argument("--method", choices=METHODS, default=None, help="path-following method (default: config)")
    p.add_argument("--mode", choices=("position", "velocity", "onboard"), default=None,
                   help="control mode (default: config, i.e. velocity)")
    p.add_argument("--config", default=None, help="station config whose [control] table is used")
    p.add_argument("--size", type=float, nargs=2, default=(1.0, 1.0), metavar=("A", "B"),
                   help="figure eight x = A sin 2s, y = B cos s (m)")
    p.add_argument("--centre", type=float, nargs=3, default=(2.0, 2.0, 1.0), metavar=("X", "Y", "Z"))
    p.add_argument("--laps", type=int, default=1)
    p.add_argument("--obstacles", action="store_true", help="four boxes inside the lobes (Appendix C)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--plot", default="recordings", metavar="DIR",
                   help="folder for the PNG plots (default recordings/, created if missing)")
    p.add_argument("--no-plot", action="store_true", help="print the errors only, write no plots")


def control_config(path: str | None):
    """[control] of a station config, or the defaults."""
    from groundstation.control.config import ControlConfig

    if path is None:
        return ControlConfig()
    from groundstation.app.config import load_config

    return load_config(path).control


def run(args: argparse.Namespace) -> int:
    from groundstation.mission import lissajous as L
    if not 1 <= args.drones <= 12:
        raise UserError(f"--drones: must be within 1..12, got {args.drones}")
    if not 1 <= args.laps <= 10:
        raise UserError(f"--laps: must be within 1..10, got {args.laps}")
    if min(args.size) <= 0.2 or max(args.size) > 5:
        raise UserError(f"--size: A and B must be within 0.2..5 m, got {args.size}")
    cfg = control_config(args.config)
    if args.method:
        cfg = dataclasses.replace(cfg, path_method=args.method)
    if args.mode:
        cfg = dataclasses.replace(cfg, mode=args.mode)
    a, b = args.size
    boxes = L.lissajous_obstacles(tuple(args.centre[:2]), a, b) if args.obstacles else None
    res = L.run_lissajous(args.drones, cfg, seed=args.seed, centre=tuple(args.centre), a=a, b=b,
                          laps=args.laps, obstacles=boxes)
    print(f"lissajous: {args.drones} drone(s), mode {cfg.mode}, method {cfg.path_method}, profile "
          f"v_max {cfg.profile.v_max:.3f} v_min {cfg.profile.v_min:.3f} m/s c {cfg.profile.c:.3f} m^2/s")
    print(f"{'drone':<8}{'max err (cm)':>14}{'RMS err (cm)':>14}{'time (s)':>10}{'nominal (s)':>13}")
    for d in res.drones:
        print(f"{d.name:<8}{100 * d.max_error:>14.2f}{100 * d.rms_error:>14.2f}{d.time:>10.2f}{d.nominal_time:>13.2f}")
    if args.drones > 1:
        print(f"closest pair of centres: {res.min_distance:.3f} m")
    if boxes:
        print(f"closest approach to an obstacle: {res.obstacle_clearance:.3f} m")
    if not args.no_plot:
        try:
            files = L.plot_run(res, args.plot, f"lissajous_{args.drones}", boxes)
        except OSError as exc:
            raise UserError(f"--plot: cannot write plots into {args.plot} ({exc.strerror or exc})") from None
        for f in files:
            print(f"wrote {f}")
    return 0
