"""`groundstation fault DRONE KIND`: inject a fault into a running simulated station.

Sends `Command(action="fault", args={drone, kind, duration, magnitude, motor, direction,
delay})` to `<prefix>/fleet/cmd`. The station side is `fault_handler(station)`, registered
as `station.handlers["fault"]`: it validates the arguments into a `sim.config.FaultSpec`
(starting `delay` s from now) and calls `station.backend.world.inject`; a station flying
real drones refuses.
"""
from __future__ import annotations

import argparse
import math
from typing import Any, Callable

from groundstation.app.bus_client import add_bus_arguments, open_client
from groundstation.app.cli_args import TIMEOUT, integer_in, number
from groundstation.bus import messages as msg
from groundstation.core import schema
from groundstation.core.errors import UserError

NAME = "fault"
HELP = "inject a simulated fault (mocap dropout, packet/link loss, motor failure, battery drop, gust)"
KINDS = ("mocap_dropout", "packet_loss", "link_loss", "motor_failure", "battery_drop", "gust")
ARGS = frozenset({"drone", "kind", "duration", "magnitude", "motor", "direction", "delay"})
MAX_DELAY = 3600.0  # s from now a fault may start (the bus command's documented bound)
MAX_DURATION = 3600.0  # s a fault from the bus may last (absent: until the station stops)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("drone", help="drone name")
    p.add_argument("kind", choices=KINDS)
    p.add_argument("--duration", type=number(0.0, MAX_DURATION, "s", open_lo=True),
                   help="seconds the fault lasts (0..3600; default: until the station stops)")
    p.add_argument("--magnitude", type=number(-30.0, 30.0), default=1.0,
                   help="fraction lost (dropout, packet loss, motor), volts (battery_drop), m/s (gust); default 1")
    p.add_argument("--motor", type=integer_in(1, 4, "motor"), default=1, help="motor_failure: motor 1..4 (default 1)")
    p.add_argument("--direction", type=number(-1000.0, 1000.0), nargs=3, metavar=("X", "Y", "Z"),
                   help="gust: wind direction (any length from 0.001)")
    p.add_argument("--delay", type=number(0.0, MAX_DELAY, "s"), default=0.0,
                   help="start this many station seconds from now (0..3600)")
    p.add_argument("--timeout", type=TIMEOUT, default=3.0, help="seconds to wait for the reply (0..600, default 3)")
    add_bus_arguments(p)


def build_command(args: argparse.Namespace) -> msg.Command:
    a: dict[str, Any] = {"drone": args.drone, "kind": args.kind, "magnitude": args.magnitude, "motor": args.motor,
                         "delay": args.delay}
    if args.duration is not None:
        a["duration"] = args.duration
    if args.direction is not None:
        a["direction"] = list(args.direction)
    for k in ("magnitude", "delay", "duration"):
        if k in a and not math.isfinite(a[k]):
            raise UserError(f"--{k}: must be a finite number, got {a[k]}")
    if args.duration is not None and args.duration <= 0:
        raise UserError("--duration: must be > 0 s")
    if args.delay < 0:
        raise UserError("--delay: must be >= 0 s")
    from sim.config import MIN_GUST_DIRECTION

    if args.direction is not None and not math.hypot(*args.direction) >= MIN_GUST_DIRECTION:
        raise UserError(f"--direction: needs a length of at least {MIN_GUST_DIRECTION:g}, got {list(args.direction)}")
    return msg.Command(action="fault", args=a)


def run(args: argparse.Namespace) -> int:
    command = build_command(args)
    with open_client(args) as bus:
        reply = bus.request(bus.keys.fleet_cmd, command, timeout=args.timeout)
    print(("ok: " if reply.ok else "refused: ") + reply.message)
    return 0 if reply.ok else 1


def fault_spec(args: dict[str, Any], now: float, names: list[str]) -> Any:
    """Validate bus `args` into a FaultSpec starting `delay` s after `now`; UserError naming the problem."""
    from sim.config import FaultSpec

    if not isinstance(args, dict):
        raise UserError("fault: args must be an object")
    unknown = sorted(set(args) - ARGS)
    if unknown:
        raise UserError(f"fault: unknown argument(s) {', '.join(map(repr, unknown))} (known: {', '.join(sorted(ARGS))})")
    drone = args.get("drone")
    if drone not in names:
        raise UserError(f"fault: unknown drone {drone!r} (known: {', '.join(names)})")
    delay = args.get("delay", 0.0)
    if isinstance(delay, bool) or not isinstance(delay, (int, float)) or not 0 <= delay <= MAX_DELAY:
        raise UserError(f"fault: delay must be a number of seconds within 0..{MAX_DELAY:g}, got {msg.brief(delay)}")
    duration = args.get("duration")
    if isinstance(duration, (int, float)) and not isinstance(duration, bool) and not 0 < duration <= MAX_DURATION:
        raise UserError(f"fault: duration must be within (0, {MAX_DURATION:g}] s (leave it out: until the station "
                        f"stops), got {msg.number(duration)}")
    data = {k: v for k, v in args.items() if k not in ("delay",)}
    data["at"] = float(now) + float(delay)
    return schema.load(FaultSpec, data, "fault command")


def fault_handler(station: Any) -> Callable[[msg.Command], msg.Reply]:
    """The station's `fault` command: inject into the simulator, refuse on real drones."""

    def handle(cmd: msg.Command) -> msg.Reply:
        world = getattr(station.backend, "world", None)
        if world is None:
            return msg.Reply(False, "fault injection needs the simulator: this station flies real drones")
        spec = fault_spec(cmd.args, station.clock.now(), station.fleet.names)
        world.inject(spec)
        dur = "until the station stops" if math.isinf(spec.duration) else f"for {spec.duration:g} s"
        return msg.Reply(True, f"{spec.kind} on {spec.drone} (magnitude {spec.magnitude:g}) from t={spec.at:.2f} s {dur}",
                         {"fault": {"kind": spec.kind, "drone": spec.drone, "at": spec.at,
                                    "duration": -1.0 if math.isinf(spec.duration) else spec.duration,
                                    "magnitude": spec.magnitude}})

    return handle
