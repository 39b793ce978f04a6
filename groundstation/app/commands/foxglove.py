"""`groundstation foxglove`: the bus live in Foxglove (and ROS 2), or a recording with Foxglove channels."""
from __future__ import annotations

import argparse
from pathlib import Path

from groundstation.app.bus_client import add_bus_arguments, open_client
from groundstation.app.cli_args import DURATION, PORT, integer_in
from groundstation.core.errors import UserError

NAME = "foxglove"
HELP = "serve the bus to the Foxglove app (WebSocket) and optionally ROS 2; or --export a recording for Foxglove"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--port", type=PORT, default=8765, help="Foxglove WebSocket port (default 8765; 0 = any free port)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--no-foxglove", action="store_true", help="no Foxglove server (with --ros2: only the ROS 2 bridge)")
    p.add_argument("--ros2", action="store_true", help="also publish drone poses as ROS 2 geometry_msgs/PoseStamped (rmw_zenoh)")
    p.add_argument("--ros2-domain", type=integer_in(0, 232, "ROS_DOMAIN_ID"), default=0, help="ROS_DOMAIN_ID (default 0)")
    p.add_argument("--ros2-namespace", default="/", help="ROS namespace of the pose topics (default /: /cf1/pose)")
    p.add_argument("--export", metavar="RECORDING", help="write RECORDING plus its Foxglove channels to --out and exit")
    p.add_argument("--out", help="output MCAP of --export (default RECORDING-foxglove.mcap)")
    p.add_argument("--write-layout", metavar="PATH", help="write a Foxglove layout for the drones of --config to PATH and exit")
    p.add_argument("--duration", type=DURATION, default=0.0, help="stop after this many seconds (default: until Ctrl-C)")
    add_bus_arguments(p)


def run(args: argparse.Namespace) -> int:
    if args.write_layout:
        from groundstation.app.config import load_config
        from groundstation.interop.foxglove_live import layout_json

        cfg_path = args.config or "config/demo.toml"
        names = [d.name for d in load_config(cfg_path).drones]
        Path(args.write_layout).write_text(layout_json(names))
        print(f"wrote {args.write_layout}: layout for {', '.join(names)} (Foxglove: Layout -> Import from file)")
        return 0
    if args.export:
        from groundstation.interop.foxglove_live import export_mcap
        from groundstation.recording.reader import read_messages

        src = Path(args.export)
        if not src.is_file():
            raise UserError(f"{src}: no such recording")
        out = Path(args.out) if args.out else src.with_name(src.stem + "-foxglove.mcap")
        n = export_mcap(src, out, read_messages)
        print(f"wrote {out}: the recording plus {n} Foxglove messages (open it in Foxglove with config/foxglove-layout.json)")
        return 0
    if args.no_foxglove and not args.ros2:
        raise UserError("--no-foxglove without --ros2 leaves nothing to serve")
    from groundstation.app.commands.console import wait_for_stop

    with open_client(args) as bus:
        live = bridge = None
        try:
            if not args.no_foxglove:
                from groundstation.interop.foxglove_live import start_foxglove

                live = start_foxglove(bus, host=args.host, port=args.port)
                print(f"foxglove at {live.url}: in the Foxglove app, Open connection -> Foxglove WebSocket", flush=True)
            if args.ros2:
                from groundstation.interop.ros2_bridge import Ros2Bridge, Ros2Options

                opts = Ros2Options(domain=args.ros2_domain, namespace=args.ros2_namespace)
                try:
                    opts.validate()
                except ValueError as exc:
                    raise UserError(f"--ros2: {exc}") from None
                bridge = Ros2Bridge(bus, opts)
                print(f"ROS 2: poses on {bridge.topic('<drone>')} (domain {opts.domain}, geometry_msgs/PoseStamped)",
                      flush=True)
            wait_for_stop(args.duration)
        finally:
            if bridge is not None:
                bridge.close()
            if live is not None:
                live.close()
    return 0
