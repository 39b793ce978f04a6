"""`groundstation router`: a Zenoh router (zenoh-python in router mode) for multi-machine labs."""
from __future__ import annotations

import argparse
import logging
import signal
import threading

from groundstation.app.cli_args import DURATION
from groundstation.app.config import BusSection, load_config
from groundstation.bus.session import Bus
from groundstation.core import schema

NAME = "router"
HELP = "run a Zenoh router so stations, consoles and tools on several machines find each other"
log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help="endpoint(s) to listen on (default tcp/127.0.0.1:7447; tcp/0.0.0.0:7447 for the lab network)")
    p.add_argument("--config", help="station config: its [bus] section supplies zenoh options (TLS, auth, ACL)")
    p.add_argument("--duration", type=DURATION, default=0.0, help="stop after this many seconds (0: until Ctrl-C)")


def bus_of(path: str) -> BusSection:
    """The [bus] table of a station config, or of a bus-only file (router.toml from
    `python -m groundstation.interop.access init`, operator and viewer files)."""
    data = schema.read_toml(path)
    if "arena" not in data and "drone" not in data:
        return schema.load(BusSection, data.get("bus", {}), path, "bus")
    return load_config(path).bus


def run(args: argparse.Namespace) -> int:
    base = bus_of(args.config) if args.config else BusSection()
    listen = args.listen or (base.listen if args.config else None) or ["tcp/127.0.0.1:7447"]
    bus = Bus(BusSection(mode="peer", listen=listen, connect=[], prefix=base.prefix, zenoh=base.zenoh),
              listen=listen, mode="router")
    print(f"zenoh router listening on {', '.join(listen)}", flush=True)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        stop.wait(args.duration or None)
    finally:
        bus.close()
    return 0
