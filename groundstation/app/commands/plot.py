"""`groundstation plot RECORDING.mcap --out DIR`: PNG figures of a recorded run for reports."""
from __future__ import annotations

import argparse
from pathlib import Path

from groundstation.core.errors import UserError

NAME = "plot"
HELP = "write PNGs of a recording: paths over the arena, cross-track error, event waiting times, battery"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording", help="an MCAP recording of the station (truncated ones are read up to the cut)")
    p.add_argument("--out", default=None, help="folder for the PNGs (default: RECORDING without .mcap)")
    p.add_argument("--config", help="station config to take the arena from when the recording has none")
    p.add_argument("--dpi", type=int, default=120, help="resolution of the PNGs (default 120)")


def run(args: argparse.Namespace) -> int:
    from groundstation.bus.regions import ArenaMap
    from groundstation.recording.plots import load_run, waiting_times, write_plots

    src = Path(args.recording)
    if not src.is_file():
        raise UserError(f"{src}: no such recording")
    arena = None
    if args.config:
        from groundstation.app.config import load_config
        cfg = load_config(args.config)
        arena = ArenaMap.from_geometry(0.0, cfg.arena, cfg.ceiling)
    out = Path(args.out) if args.out else src.with_suffix("")
    run_data = load_run(src)
    if not 30 <= args.dpi <= 600:
        raise UserError(f"--dpi {args.dpi}: must be within 30..600")
    pngs = write_plots(run_data, out, arena, args.dpi)
    ids, w, _, status = waiting_times(run_data)
    served = sum(s == "done" for s in status)
    print(f"{src}: {run_data.messages} messages, {len(run_data.tracks)} drones, {len(ids)} events ({served} served)")
    for p in pngs:
        print(f"wrote {p}")
    return 0
