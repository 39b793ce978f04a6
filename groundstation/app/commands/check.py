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
    return 0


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
