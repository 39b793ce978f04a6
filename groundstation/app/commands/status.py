"""`groundstation status`: the fleet as the bus sees it (listens for a moment)."""
from __future__ import annotations

import argparse
import threading
import time
from typing import Callable

from groundstation.app.bus_client import add_bus_arguments, open_client
from groundstation.app.cli_args import number
from groundstation.bus import messages as msg
from groundstation.core.errors import UserError

NAME = "status"
HELP = "print the fleet's state as seen on the bus"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--wait", type=number(0.0, 3600.0, "s", open_lo=True), default=1.0,
                   help="seconds to listen (0..3600, default 1)")
    add_bus_arguments(p)


def run(args: argparse.Namespace) -> int:
    states: dict[str, msg.DroneState] = {}
    poses: dict[str, msg.DronePose] = {}
    lock = threading.Lock()
    with open_client(args) as bus:
        def keep_latest(kind: type, into: dict) -> Callable[[str, bytes], None]:
            """A subscriber keeping the latest message of each drone (bad payloads skipped)."""
            def on_sample(key: str, payload: bytes) -> None:
                try:
                    m = msg.decode(kind, payload, key)
                except UserError:
                    return
                with lock:
                    into[m.name] = m
            return on_sample

        bus.subscribe(f"{bus.keys.prefix}/drone/*/state", keep_latest(msg.DroneState, states))
        bus.subscribe(f"{bus.keys.prefix}/drone/*/pose", keep_latest(msg.DronePose, poses))
        time.sleep(args.wait)
    if not states:
        raise UserError(f"no station heard on prefix {bus.keys.prefix!r} within {args.wait:g} s")
    print(f"{'drone':<10} {'state':<11} {'onboard':<15} {'battery':>7} {'link':>5}  position (m)           task")
    for name in sorted(states):
        s = states[name]
        p = poses.get(name)
        pos = " ".join(f"{v:6.2f}" for v in p.position) if p else "   -"
        print(f"{name:<10} {s.state:<11} {s.onboard_state:<15} {s.battery_v:6.2f}V {s.link_quality:5.2f}  {pos:<22} {s.task}")
    return 0
