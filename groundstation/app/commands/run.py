"""`groundstation run CONFIG`: the station process: connect the fleet and serve commands."""
from __future__ import annotations

import argparse
import logging
import signal
import sys

from groundstation.app.cli_args import DURATION, PORT
from groundstation.app.config import load_config
from groundstation.core.errors import UserError
from groundstation.recording.recorder import folder_problem

NAME = "run"
HELP = "connect the fleet of CONFIG and serve commands on the bus until Ctrl-C"
log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("config")
    p.add_argument("--listen", action="append", metavar="ENDPOINT", help="bus endpoint (default: the config's)")
    p.add_argument("--no-record", action="store_true")
    p.add_argument("--duration", type=DURATION, default=0.0,
                   help="stop (landing everything) after this many seconds (0..86400; 0: until Ctrl-C)")
    p.add_argument("--lockstep", action="store_true", help="sim only: run as fast as possible instead of real time")
    p.add_argument("--console", action="store_true", help="serve the operator console (printed URL)")
    p.add_argument("--console-host", default="127.0.0.1", help="console address (default loopback only)")
    p.add_argument("--console-port", type=PORT, default=8080, help="console port (default 8080; 0 = any free)")
    p.add_argument("--group", action="store_true", help="start with the group system enabled (events are served)")


def run(args: argparse.Namespace) -> int:
    from groundstation.app.station import Station
    cfg = load_config(args.config)
    problem = folder_problem(cfg.recording.folder) if cfg.recording.enabled and not args.no_record else None
    if problem:
        raise UserError(f"{args.config}: recording.folder {cfg.recording.folder!r}: {problem} (or --no-record)")
    station = Station(cfg, args.config, listen=args.listen, record=False if args.no_record else None,
                      realtime=not args.lockstep)
    stop = {"now": False}

    def request_stop(*_):
        stop["now"] = True

    signal.signal(signal.SIGTERM, request_stop)
    signal.signal(signal.SIGINT, request_stop)
    try:
        station.start()
        if args.group:
            station.enable_group_system(True)
        if args.console:
            console = station.start_console(host=args.console_host, port=args.console_port)
            print(f"operator console: {console.url}", flush=True)
        t_end = station.clock.now() + args.duration if args.duration > 0 else None
        print(f"station running: {len(cfg.drones)} drone(s), bus {', '.join(args.listen or cfg.bus.listen)}, "
              f"prefix {cfg.bus.prefix!r}" + (f", recording {station.recording}" if station.recording else ""),
              flush=True)
        try:
            station.run(lambda f: stop["now"] or (t_end is not None and station.clock.now() >= t_end))
        except UserError:
            raise
        except Exception as exc:  # the loop cannot go on: land what flies, stop, leave the bus, exit non-zero
            log.debug("the station loop failed", exc_info=True)  # -vv shows where
            failure = f"{type(exc).__name__}: {exc}"
        else:
            failure = ""
    finally:
        station.shutdown()
    if failure:
        print(f"groundstation run: error: the station loop stopped ({failure}); it landed what it could, "
              "stopped every motor and left the bus", file=sys.stderr, flush=True)
        return 1
    print("station stopped; all drones landed or stopped", flush=True)
    return 0
