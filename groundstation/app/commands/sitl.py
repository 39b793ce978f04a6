"""`groundstation sitl --drones N --port P`: N simulated Crazyflies on CRTP/UDP links.

Each drone listens on its own UDP port (udp://HOST:P, P+1, ...): connect cfclient, cflib
scripts or `groundstation run config/sitl.toml` to them. Runs in real time until
interrupted or for `--duration` seconds.
"""
from __future__ import annotations

import argparse
import sys
import time

from groundstation.app.cli_args import DURATION, number
from groundstation.core.errors import UserError

NAME = "sitl"
HELP = "run N simulated Crazyflies serving cflib's CRTP protocol on UDP links (udp://127.0.0.1:PORT)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--drones", type=int, default=4, help="number of simulated Crazyflies (1..64, default 4)")
    p.add_argument("--port", type=int, default=19850,
                   help="UDP port of the first drone, the others follow (default 19850, what cflib scans; 0 = any free)")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    p.add_argument("--broadcast-port", type=int, default=None,
                   help="UDP port of the simulated radio's broadcast address for packed poses (default PORT-1; 0 = any free)")
    p.add_argument("--duration", type=DURATION, default=0.0, help="stop after this many seconds (default: run until Ctrl-C)")
    p.add_argument("--spacing", type=number(0.2, 10.0, "m"), default=0.5, help="start grid spacing in metres (default 0.5)")
    p.add_argument("--start", action="append", default=[], metavar="X,Y",
                   help="one drone's start position in metres (repeat once per drone, in order; default: a grid "
                        "--spacing apart)")
    p.add_argument("--require-arming", action="store_true",
                   help="drones wait for an arming request, as a Crazyflie 2.1 Brushless (default: they arm "
                        "themselves, as a Crazyflie 2.1)")
    p.add_argument("--seed", type=int, default=0, help="simulator seed (default 0)")


def parse_starts(texts: list[str], n: int):
    """`--start X,Y[,Z]` values -> (n, 3) positions; one per drone, finite, on or above the floor."""
    import math

    import numpy as np

    if len(texts) != n:
        raise UserError(f"--start: give one per drone: {n} drones, {len(texts)} --start values")
    rows = []
    for t in texts:
        try:
            v = [float(x) for x in t.split(",")]
        except ValueError:
            v = []
        if len(v) not in (2, 3) or not all(math.isfinite(x) for x in v) or (len(v) == 3 and v[2] < 0):
            raise UserError(f"--start: {t!r} is not X,Y or X,Y,Z in metres (Z >= 0)")
        rows.append(v + [0.0] * (3 - len(v)))
    return np.array(rows)


def run(args: argparse.Namespace) -> int:
    from sim.crtp.sitl import Sitl, grid_starts
    from sim.errors import SimError

    if not 1 <= args.drones <= 64:
        raise UserError(f"--drones must be within 1..64, got {args.drones}")
    if not (args.port == 0 or 1024 <= args.port <= 65535 - args.drones):
        raise UserError(f"--port must be 0 or within 1024..{65535 - args.drones}, got {args.port}")
    if args.duration < 0 or args.spacing < 0.2:
        raise UserError("--duration must be >= 0 and --spacing >= 0.2 m")
    ports = None if args.port == 0 else [args.port + k for k in range(args.drones)]
    bport = args.broadcast_port if args.broadcast_port is not None else (0 if args.port == 0 else args.port - 1)
    names = [f"cf{k + 1}" for k in range(args.drones)]
    starts = parse_starts(args.start, args.drones) if args.start else grid_starts(args.drones, args.spacing)
    try:
        sitl = Sitl(names, starts, ports=ports, host=args.host, broadcast_port=bport, seed=args.seed,
                    auto_arming=not args.require_arming)
    except SimError as exc:
        raise UserError(f"--start: {exc}") from None
    except OSError as exc:
        raise UserError(f"cannot bind UDP ports on {args.host} (from {args.port}): {exc.strerror or exc}") from None
    with sitl:
        for name, uri, aid, st in zip(names, sitl.uris, sitl.address_ids.values(), starts):
            print(f"{name}  {uri}  (packed-pose id {aid}, start {st[0]:g},{st[1]:g})")
        print(f"broadcast  {sitl.broadcast_uri}  (set [radio] sim_broadcast to this for packed poses)")
        sys.stdout.flush()
        t0 = time.monotonic()
        try:
            while args.duration == 0 or time.monotonic() - t0 < args.duration:
                time.sleep(min(0.2, max(0.01, args.duration - (time.monotonic() - t0))) if args.duration else 0.2)
        except KeyboardInterrupt:
            pass
        counts = sitl.server.counts()
    print(f"stopped after {time.monotonic() - t0:.1f} s; packets received: setpoints {int(counts[:, 0].sum())}, "
          f"poses {int(counts[:, 1].sum())}, other {int(counts[:, 2].sum())}")
    return 0
