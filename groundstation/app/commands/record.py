"""`groundstation record`: record a running bus (every topic under the prefix) to MCAP."""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from groundstation.app.bus_client import add_bus_arguments, open_client
from groundstation.app.cli_args import DURATION, number
from groundstation.core.errors import UserError
from groundstation.recording.recorder import McapRecorder, describe_os_error, recording_path

NAME = "record"
HELP = "record every topic of a running station's bus to an MCAP file"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", help="output file (default recordings/bus-<time>.mcap)")
    p.add_argument("--duration", type=DURATION, default=0.0, help="stop after this many seconds (0: until Ctrl-C)")
    p.add_argument("--flush-interval", type=number(0.05, 1.0, "s"), default=0.5,
                   help="seconds between flushes (max data lost on a kill)")
    add_bus_arguments(p)


def run(args: argparse.Namespace) -> int:
    out = args.out or recording_path("recordings", "bus")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with open_client(args) as bus:
        try:
            rec = McapRecorder(out, bus.keys, args.flush_interval, on_error=lambda reason: stop.set())
        except OSError as exc:
            raise UserError(f"{out}: cannot write a recording there ({describe_os_error(exc)})") from None
        bus.subscribe(bus.keys.everything, lambda key, payload: rec.write(key, payload))
        print(f"recording {bus.keys.everything} to {out}", flush=True)
        t0 = time.monotonic()
        try:
            stop.wait(args.duration or None)
        except KeyboardInterrupt:
            pass
        finally:
            bus.close()
            rec.close()
    if rec.failed:
        print(f"groundstation record: error: {rec.failed}", file=sys.stderr)
        return 1
    print(f"{rec.count} messages in {time.monotonic() - t0:.1f} s -> {out}")
    return 0
