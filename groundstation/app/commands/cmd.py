"""`groundstation cmd ACTION [DRONE] [X Y Z]`: command a running station over Zenoh."""
from __future__ import annotations

import argparse
import json

from groundstation.app.bus_client import add_bus_arguments, open_client
from groundstation.bus import messages as msg
from groundstation.bus.keys import Keys
from groundstation.core.errors import UserError

NAME = "cmd"
HELP = "send takeoff | land | goto | hover | estop | reset | gains to a running station"
ACTIONS = ("takeoff", "land", "goto", "hover", "estop", "reset", "gains")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("action", choices=ACTIONS)
    p.add_argument("drone", nargs="?", default="all", help="drone name, or 'all' (default)")
    p.add_argument("xyz", nargs="*", type=float, help="goto: target x y z in metres")
    p.add_argument("--height", type=float, help="takeoff height (m)")
    p.add_argument("--gains", help='gains: JSON object, e.g. \'{"kp_xy": 2.0}\'')
    p.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for the reply")
    add_bus_arguments(p)


def build_command(args: argparse.Namespace) -> msg.Command:
    if args.action == "goto":
        if args.drone == "all":
            raise UserError("goto needs a drone name: groundstation cmd goto cf1 1.0 2.0 0.5")
        if len(args.xyz) != 3:
            raise UserError(f"goto needs x y z (3 numbers), got {len(args.xyz)}")
        return msg.Command(action="goto", position=list(args.xyz))
    if args.xyz:
        raise UserError(f"{args.action} takes no coordinates")
    if args.action == "gains":
        if args.drone == "all" or not args.gains:
            raise UserError('gains needs a drone and --gains \'{"name": value}\'')
        try:
            gains = json.loads(args.gains)
        except ValueError as exc:
            raise UserError(f"--gains: not JSON ({exc})") from None
        if not isinstance(gains, dict) or not all(isinstance(v, (int, float)) for v in gains.values()):
            raise UserError("--gains: must be a JSON object of numbers")
        return msg.Command(action="gains", gains={k: float(v) for k, v in gains.items()})
    extra = {"height": args.height} if args.height is not None else {}
    return msg.Command(action=args.action, args=extra)


def run(args: argparse.Namespace) -> int:
    command = build_command(args)
    with open_client(args) as bus:
        keys: Keys = bus.keys
        key = keys.fleet_cmd if args.drone == "all" else keys.drone_cmd(args.drone)
        reply = bus.request(key, command, timeout=args.timeout)
    print(("ok: " if reply.ok else "refused: ") + reply.message)
    return 0 if reply.ok else 1
