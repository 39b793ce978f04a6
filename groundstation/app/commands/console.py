"""`groundstation console`: the operator console (web page) for a running station, as its own bus client."""
from __future__ import annotations

import argparse
import signal
import threading

from groundstation.app.bus_client import add_bus_arguments, open_client
from groundstation.app.cli_args import DURATION, PORT
from groundstation.core.errors import UserError

NAME = "console"
HELP = "serve the operator web console for a running station (loopback only unless --host is given)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--port", type=PORT, default=8080, help="HTTP/WebSocket port (default 8080; 0 = any free port)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--duration", type=DURATION, default=0.0, help="stop after this many seconds (default: until Ctrl-C)")
    add_bus_arguments(p)


def wait_for_stop(duration: float) -> None:
    """Block until SIGINT/SIGTERM (or `duration` s when > 0)."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    stop.wait(duration if duration > 0 else None)


def run(args: argparse.Namespace) -> int:
    from groundstation.console import start_console
    from groundstation.console.server import ConsoleOptions
    from groundstation.control.config import GAIN_FIELDS

    if not 0 <= args.port <= 65535:
        raise UserError(f"--port {args.port}: must be within 0..65535")
    with open_client(args) as bus:
        server = start_console(bus, host=args.host, port=args.port, options=ConsoleOptions(gain_fields=GAIN_FIELDS))
        try:
            print(f"console at {server.url} (bus prefix {bus.keys.prefix!r}); Ctrl-C to stop", flush=True)
            wait_for_stop(args.duration)
        finally:
            server.close()
    return 0
