"""`groundstation check CONFIG`: validate a station config and print what it found."""
from __future__ import annotations

import argparse

from groundstation.app.config import load_config
from groundstation.core.errors import UserError
from groundstation.recording.recorder import folder_problem

NAME = "check"
HELP = "validate a station config file and print what it describes"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", help="station config (TOML)")
    p.add_argument("--no-timing", action="store_true",
                   help="skip timing the control loop on this machine (a second or two with the fleet simulated)")


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    problem = folder_problem(cfg.recording.folder) if cfg.recording.enabled else None
    if problem:
        raise UserError(f"{args.config}: recording.folder {cfg.recording.folder!r}: {problem}")
    a = cfg.arena
    kinds = sorted({d.driver for d in cfg.drones})
    print(f"{args.config}: OK")
    print(f"  arena     {' x '.join(f'{s:g}' for s in a.size)} m at {a.resolution:g} m "
          f"({' x '.join(map(str, a.shape))} cells, {len(a.obstacles)} obstacle(s), {int(a.free_mask.sum())} free)")
    print(f"  fleet     {len(cfg.drones)} drone(s), driver {', '.join(kinds)}; loop {cfg.station.rate:g} Hz, "
          f"clock {'wall' if not cfg.all_sim else cfg.station.clock}, seed {cfg.station.seed}")
    for d in cfg.drones:
        print(f"    {d.name:<10} {d.driver:<9} uri={d.uri or '-':<32} mocap_body={d.mocap_body or d.name:<10} "
              f"start={d.start} speed={d.speed:g} m/s")
    print(f"  mocap     {cfg.mocap.kind}{' @ ' + cfg.mocap.host if cfg.mocap.host else ''}")
    b = cfg.bus
    print(f"  bus       {b.mode}, listen {', '.join(b.listen) or '-'}, connect {', '.join(b.connect) or '-'}, "
          f"prefix {b.prefix!r}, multicast scouting {'on' if b.multicast_scouting else 'off'}")
    print(f"  recording {'on -> ' + cfg.recording.folder if cfg.recording.enabled else 'off'}")
    for line in _component_checks(cfg, args.config):
        print(f"  {line}")
    for line in _endpoint_checks(cfg, args.config):
        print(f"  {line}")
    if not args.no_timing:
        print(f"  timing    {_timing_check(cfg, args.config)}")
    return 0


def _timing_check(cfg, where: str) -> str:
    """Refuse a fleet the loop cannot tick at `[station] rate` on this machine; warn when close."""
    from groundstation.app.timing import REFUSE_AT, WARN_AT, measure_tick

    timing = measure_tick(cfg)
    n, rate = len(cfg.drones), cfg.station.rate
    if timing.load > REFUSE_AT:
        most = max(1, int(n * REFUSE_AT / timing.load))
        fit = int(rate * REFUSE_AT / timing.load)
        lower = f"lower station.rate to {fit} Hz or less, or " if fit >= 10 else ""
        raise UserError(f"{where}: station.rate: the loop cannot tick {n} drone(s) at {rate:g} Hz on this machine: "
                        f"{timing.describe()}; {lower}fly fewer drones (about {most}); --no-timing skips this check")
    if timing.load > WARN_AT:
        return f"warning: {timing.describe()}: little margin for the bus, recorder and other programs"
    return timing.describe()


def _endpoint_checks(cfg, where: str) -> list[str]:
    """What `run` would trip on when it opens the bus: a listen address that is not this machine's
    (an error), a port some program already listens on (a warning: a station may be running)."""
    import errno
    import re
    import socket

    lines = []
    for k, ep in enumerate(cfg.bus.listen):
        m = re.match(r"^tcp/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d+)", ep)
        if not m:
            continue
        host, port = m.group(1).strip("[]"), int(m.group(2))
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        with socket.socket(family, socket.SOCK_STREAM) as sock:
            try:
                sock.bind((host, port))
            except socket.gaierror:
                raise UserError(f"{where}: bus.listen[{k}]: {ep!r}: host {host!r} is not known on this machine") from None
            except OSError as exc:
                if exc.errno == errno.EADDRINUSE:
                    lines.append(f"warning   bus.listen[{k}] {ep}: the port is in use now (is a station already running?)")
                elif exc.errno == errno.EADDRNOTAVAIL:
                    raise UserError(f"{where}: bus.listen[{k}]: {ep!r}: {host} is not an address of this machine") from None
                else:
                    lines.append(f"warning   bus.listen[{k}] {ep}: cannot listen there now ({exc.strerror})")
    return lines


def _component_checks(cfg, where: str) -> list[str]:
    """Each component validates its own table; the radio budget is checked for real fleets."""
    lines = [f"control   mode {cfg.control.mode}"]
    if cfg.all_sim:
        sim = cfg.sim
        lines.append(f"sim       physics {sim.physics_rate:g} Hz, mocap {sim.mocap_rate:g} Hz, {len(sim.faults)} fault(s)")
    else:
        from drivers.radio import check_radio_budget

        for text in check_radio_budget(cfg, where):
            lines.append(f"radio     {text}")
    return lines
