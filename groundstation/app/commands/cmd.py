"""`groundstation cmd ACTION [DRONE] [X Y Z]`: command a running station over Zenoh."""
from __future__ import annotations

import argparse
import json
import math

from groundstation.app.bus_client import add_bus_arguments, open_client
from groundstation.app.cli_args import COORDINATE, TIMEOUT, number
from groundstation.bus import messages as msg
from groundstation.bus.keys import Keys
from groundstation.bus.messages import MAX_HEIGHT
from groundstation.core.errors import UserError

NAME = "cmd"
HELP = "send takeoff | land | goto | hover | estop | reset | gains to a running station"
ACTIONS = ("takeoff", "land", "goto", "hover", "estop", "reset", "release", "gains")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("action", choices=ACTIONS)
    p.add_argument("drone", nargs="?", default="all", help="drone name, or 'all' (default)")
    p.add_argument("xyz", nargs="*", type=COORDINATE, help="goto: target x y z in metres")
    p.add_argument("--height", type=number(0.1, MAX_HEIGHT, "m"), help="takeoff height (m, 0.1..10 and below the ceiling)")
    p.add_argument("--gains", help='gains: JSON object, e.g. \'{"kp_xy": 2.0}\'')
    p.add_argument("--timeout", type=TIMEOUT, default=3.0, help="seconds to wait for the reply (0..600, default 3)")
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
            gains = json.loads(args.gains, parse_constant=lambda c: float(c))
        except (ValueError, RecursionError) as exc:
            raise UserError(f"--gains: not JSON ({str(exc)[:80]})") from None
        if not isinstance(gains, dict) or not gains or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in gains.values()):
            raise UserError('--gains: must be a JSON object of finite numbers, e.g. \'{"pos_kp_xy": 2.0}\'')
        return msg.Command(action="gains", gains={k: float(v) for k, v in gains.items()})
    if args.gains:
        raise UserError(f"--gains: only for the gains action, not {args.action}")
    extra = {"height": args.height} if args.height is not None else {}
    if extra and args.action != "takeoff":
        raise UserError(f"--height: only for takeoff, not {args.action}")
    return msg.Command(action=args.action, args=extra)


def run(args: argparse.Namespace) -> int:
    command = build_command(args)
    with open_client(args) as bus:
        keys: Keys = bus.keys
        key = keys.fleet_cmd if args.drone == "all" else keys.drone_cmd(args.drone)
        reply = bus.request(key, command, timeout=args.timeout)
    print(("ok: " if reply.ok else "refused: ") + reply.message)
    return 0 if reply.ok else 1
