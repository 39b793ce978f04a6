"""`groundstation demo [CONFIG]`: the main job, a whole flight in simulation with a summary."""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from ..config import load_config
from ..errors import UserError

NAME = "demo"
HELP = "fly the simulated fleet of CONFIG (default config/demo.toml) and print a summary"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", nargs="?", default="config/demo.toml")
    p.add_argument("--listen", action="append", metavar="ENDPOINT", help="bus endpoint (default: the config's)")
    p.add_argument("--no-record", action="store_true", help="do not write an MCAP recording")
    p.add_argument("--recording-dir", help="folder for the recording (default: the config's)")
    p.add_argument("--realtime", action="store_true", help="pace the simulation to the wall clock")
    p.add_argument("--laps", type=int, default=1, help="laps of the pattern (default 1)")
    p.add_argument("--max-time", type=float, default=300.0, help="give up after this much sim time (s)")


def run(args: argparse.Namespace) -> int:
    from ..flight_log import FlightLog
    from ..pattern import PatternScript
    from ..station import Station
    cfg = load_config(args.config)
    if not cfg.all_sim:
        raise UserError(f"{args.config}: the demo flies simulated drones only; use `groundstation run` for hardware")
    if args.laps < 1:
        raise UserError("--laps must be at least 1")
    station = Station(cfg, args.config, listen=args.listen, record=False if args.no_record else None,
                      recording_dir=args.recording_dir, realtime=args.realtime or None)
    flog = FlightLog(station.fleet.names)
    script = PatternScript(station.fleet, laps=args.laps)
    world = station.backend.world

    def observe(fleet) -> None:
        flog.update(fleet.dt, world.positions, fleet.airborne,
                    fleet.command.cross_track_error if fleet.command is not None else np.zeros(len(fleet.names)))

    wall0 = time.monotonic()
    try:
        station.start()
        station.fleet.listeners.append(script)
        station.fleet.listeners.append(observe)
        station.run(lambda f: script.finished, max_time=args.max_time)
    finally:
        station.shutdown()
    wall = time.monotonic() - wall0
    print_summary(station, flog, script.phase, wall)
    return 0 if script.phase == "done" else 1


def print_summary(station, flog, outcome: str, wall: float) -> None:
    f = station.fleet
    t = station.clock.now()
    out = sys.stdout
    print(f"demo {outcome}: {len(f.names)} drones, {t:.1f} s simulated in {wall:.1f} s wall "
          f"({t / max(wall, 1e-9):.1f}x real time); loop tick p99 {f.stats.p99_ms():.2f} ms", file=out)
    print(f"{'drone':<8} {'state':<10} {'distance':>9} {'max xte':>8} {'rms xte':>8}", file=out)
    for i, name in enumerate(f.names):
        print(f"{name:<8} {f.states[i].value:<10} {flog.distance[i]:8.2f}m {flog.max_cte[i] * 100:6.1f}cm "
              f"{flog.rms_cte[i] * 100:6.1f}cm", file=out)
    if flog.min_pair:
        print(f"min separation {flog.min_separation:.2f} m ({flog.min_pair[0]}-{flog.min_pair[1]})", file=out)
    print(f"alerts {len(f.alerts)}; bus messages {station.outbox.count}", file=out)
    if station.recording:
        print(f"recording {station.recording}", file=out)
