"""`groundstation demo [CONFIG]`: the main job, the whole system in simulation.

N drones take off, spread to the optimal coverage, serve a Poisson stream of events
(the m closest UAVs go, the rest re-cover), land; prints a summary table and writes the
MCAP recording and a PNG like the report's Fig. 17. `--pattern` flies the scripted
square instead (no group system).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from groundstation.app.cli_args import PORT, number
from groundstation.app.config import load_config
from groundstation.core.errors import UserError

NAME = "demo"
HELP = "fly the whole mission of CONFIG (default config/demo.toml) in simulation and print a summary"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", nargs="?", default="config/demo.toml")
    p.add_argument("--listen", action="append", metavar="ENDPOINT", help="bus endpoint (default: the config's)")
    p.add_argument("--no-record", action="store_true", help="do not write an MCAP recording")
    p.add_argument("--recording-dir", help="folder for the recording and the PNG (default: the config's)")
    p.add_argument("--realtime", action="store_true", help="pace the simulation to the wall clock")
    p.add_argument("--events", type=int, help="number of events in the stream (default: the config's mission.event_count)")
    p.add_argument("--pattern", action="store_true", help="fly the scripted square pattern instead of the mission")
    p.add_argument("--max-time", type=number(0.0, 86400.0, "s", open_lo=True), default=900.0,
                   help="give up after this much sim time (s)")
    p.add_argument("--no-console", action="store_true", help="do not serve the operator console")
    p.add_argument("--console-port", type=PORT, default=0, help="console port on 127.0.0.1 (default: any free port)")


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from groundstation.app.station import Station
    from groundstation.mission.flight_log import FlightLog
    from groundstation.mission.pattern import PatternScript
    from groundstation.mission.script import MissionScript

    cfg = load_config(args.config)
    if not cfg.all_sim:
        raise UserError(f"{args.config}: the demo flies simulated drones only; use `groundstation run` for hardware")
    if args.events is not None:
        if args.events < 1:
            raise UserError("--events must be at least 1")
        cfg = replace(cfg, mission=replace(cfg.mission, event_count=args.events))
    if not args.pattern and cfg.mission.event_count < 1:
        raise UserError(f"{args.config}: mission.event_count is 0; give --events N or use --pattern")
    station = Station(cfg, args.config, listen=args.listen, record=False if args.no_record else None,
                      recording_dir=args.recording_dir, realtime=args.realtime or None)
    flog = FlightLog(station.fleet.names)
    script = PatternScript(station.fleet) if args.pattern else MissionScript(station)
    world = station.backend.world

    def observe(fleet) -> None:
        cte = fleet.command.cross_track_error if fleet.command is not None else np.zeros(len(fleet.names))
        flog.update(fleet.dt, world.positions, fleet.airborne, cte)

    wall0 = time.monotonic()
    try:
        station.start()
        if not args.no_console:
            console = station.start_console(port=args.console_port)
            print(f"operator console: {console.url}", file=sys.stderr, flush=True)
        if not args.pattern:
            station.enable_group_system(False)  # builds the coverage table before take-off
        station.fleet.listeners.append(script)
        station.fleet.listeners.append(observe)
        station.run(lambda f: script.finished, max_time=args.max_time)
    finally:
        station.shutdown()
    wall = time.monotonic() - wall0
    png = None
    if isinstance(script, MissionScript) and station.group is not None:  # not --pattern
        from groundstation.mission.plot import plot_mission

        folder = Path(args.recording_dir or cfg.recording.folder)
        stem = station.recording.stem if station.recording else "mission"
        png = plot_mission(folder / f"{stem}.png", station.group, station.fleet.names, np.array(script.tracks))
    print_summary(station, flog, script.phase, wall, png)
    return 0 if script.phase == "done" else 1


def print_summary(station, flog, outcome: str, wall: float, png=None) -> None:
    f = station.fleet
    t = station.clock.now()
    out = sys.stdout
    print(f"demo {outcome}: {len(f.names)} drones, {t:.1f} s simulated in {wall:.1f} s wall "
          f"({t / max(wall, 1e-9):.1f}x real time); loop tick p99 {f.stats.p99_ms():.2f} ms", file=out)
    g = station.group
    if g is not None:
        evs = list(g.events.values())
        done = [e for e in evs if e.status.value == "done"]
        failed = [e for e in evs if e.status.value == "failed"]
        w = g.waiting_times()
        wait = f"waiting mean {w.mean():.2f} s, p95 {np.percentile(w, 95):.2f} s" if len(w) else "no waiting times"
        print(f"events {len(evs)}: served {len(done)}, failed {len(failed)}; {wait}", file=out)
        for e in failed:
            print(f"  event {e.id} failed: {e.reason}", file=out)
    print(f"{'drone':<8} {'state':<10} {'distance':>9} {'max xte':>8} {'rms xte':>8}", file=out)
    for i, name in enumerate(f.names):
        print(f"{name:<8} {f.states[i].value:<10} {flog.distance[i]:8.2f}m {flog.max_cte[i] * 100:6.1f}cm "
              f"{flog.rms_cte[i] * 100:6.1f}cm", file=out)
    print(f"total flight distance {flog.distance.sum():.1f} m", file=out)
    if flog.min_pair:
        print(f"min separation {flog.min_separation:.2f} m ({flog.min_pair[0]}-{flog.min_pair[1]})", file=out)
    print(f"alerts {len(f.alerts)}; bus messages {station.outbox.count}", file=out)
    if station.recording:
        print(f"recording {station.recording}", file=out)
    if png:
        print(f"figure {png}", file=out)
