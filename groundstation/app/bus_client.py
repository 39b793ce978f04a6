"""Shared CLI plumbing for commands that join a running station's bus as a client peer."""
from __future__ import annotations

import argparse
import os

from groundstation.app.config import BusSection
from groundstation.bus.session import Bus
from groundstation.core.errors import UserError

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def add_bus_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="station config whose [bus] section to use (default: config/demo.toml if present)")
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="zenoh endpoint of the station or router "
                        f"(default: the config's listen endpoint, else {DEFAULT_ENDPOINT})")
    p.add_argument("--prefix", help="key prefix (default: the config's, else gs)")


def bus_section(args: argparse.Namespace) -> BusSection:
    base = BusSection()
    path = args.config or ("config/demo.toml" if os.path.exists("config/demo.toml") and not args.connect else None)
    if path:
        from groundstation.app.commands.router import bus_of
        base = bus_of(path)
    connect = args.connect or (base.connect if base.mode == "client" else base.listen) or [DEFAULT_ENDPOINT]
    for ep in connect:
        if "/" not in ep:
            raise UserError(f"--connect {ep!r}: expected an endpoint such as {DEFAULT_ENDPOINT}")
    return BusSection(mode="peer", listen=[], connect=list(connect), prefix=args.prefix or base.prefix,
                      multicast_scouting=False, zenoh=base.zenoh)


def open_client(args: argparse.Namespace) -> Bus:
    return Bus(bus_section(args), listen=[])
