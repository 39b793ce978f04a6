"""`groundstation replay FILE`: re-publish a recording on the bus at 1x or faster."""
from __future__ import annotations

import argparse
import time

from groundstation.app.bus_client import add_bus_arguments, bus_section
from groundstation.app.cli_args import number
from groundstation.bus.session import Bus
from groundstation.core.errors import UserError
from groundstation.recording.reader import read_messages, summarize

NAME = "replay"
HELP = "re-publish an MCAP recording on the bus (--speed 1 = real time, 0 = as fast as possible)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file")
    p.add_argument("--speed", type=number(0.0, 1000.0), default=1.0, help="time factor (default 1; 0 = no pacing)")
    p.add_argument("--listen", action="append", metavar="ENDPOINT", help="listen here so subscribers can connect")
    p.add_argument("--include-commands", action="store_true", help="also replay recorded commands (off: never re-command drones)")
    add_bus_arguments(p)


def run(args: argparse.Namespace) -> int:
    if args.speed < 0:
        raise UserError(f"--speed must be >= 0, got {args.speed}")
    summary = summarize(args.file)  # fails early with a clear message on a bad file
    section = bus_section(args)
    bus = Bus(section, listen=args.listen or [])
    sent = 0
    try:
        t_first = None
        wall0 = time.monotonic()
        for topic, t_ns, payload in read_messages(args.file):
            if not args.include_commands and (topic.endswith("/cmd") or topic.endswith("/cmd/reply")):
                continue
            if t_first is None:
                t_first = t_ns
            if args.speed > 0:
                due = wall0 + (t_ns - t_first) / 1e9 / args.speed
                dt = due - time.monotonic()
                if dt > 0:
                    time.sleep(dt)
            bus.put_bytes(topic, payload)
            sent += 1
    finally:
        bus.close()
    print(f"replayed {sent} of {summary.messages} messages from {args.file}"
          + (" (recording was truncated)" if summary.truncated else ""))
    return 0
