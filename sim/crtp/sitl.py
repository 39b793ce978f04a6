"""Software in the loop: N simulated Crazyflies (one SimWorld) served on CRTP/UDP links.

`Sitl(names, starts)` builds the world and a `CrtpServer` (one port per drone plus a
broadcast port for packed poses) and runs them in real time; `uris` are what cflib (and
`drivers.crazyflie.CrazyflieDriver`) connect to. The world is the same physics and
firmware model the in-process sim driver flies.
"""
from __future__ import annotations

import math

import numpy as np

from sim.crtp.server import CrtpServer, free_udp_ports

DEFAULT_PORT = 19850  # cflib's UDP scan probes 19850..19859
# Floor impacts faster than this break the simulated drone. The firmware itself notices only
# a tumble (supervisor.c), never a landing: a drop from the few centimetres where cflib's
# MotionCommander stops its motors (about 1 m/s) is a normal landing, a fall from 0.8 m is not.
SITL_CRASH_SPEED = 4.0


def grid_starts(n: int, spacing: float = 0.5, origin: tuple[float, float] = (0.5, 0.5)) -> np.ndarray:
    """(n, 3) floor positions on a square grid `spacing` metres apart."""
    cols = max(1, math.ceil(math.sqrt(n)))
    k = np.arange(n)
    return np.stack([origin[0] + spacing * (k % cols), origin[1] + spacing * (k // cols), np.zeros(n)], axis=1)


class Sitl:
    """A running set of simulated Crazyflies; `with Sitl(...) as s:` starts and stops it."""

    def __init__(self, names: list[str], starts: np.ndarray, sim_config=None, ports: list[int] | None = None,
                 host: str = "127.0.0.1", broadcast_port: int | None = 0, tick_rate: float = 100.0,
                 seed: int | None = None, link_rate: float = 1000.0, auto_arming: bool = True) -> None:
        from sim.config import SimConfig
        from sim.world import SimWorld

        if sim_config is None:
            sim_config = SimConfig(crash_speed=SITL_CRASH_SPEED)
        self.world = SimWorld(list(names), np.asarray(starts, dtype=float), sim_config, seed=seed)
        self.world.advance(self.world.dt)  # compile the physics kernel before any link is up
        ports = list(ports) if ports is not None else free_udp_ports(len(names), host)
        if len(ports) != len(names):
            raise ValueError(f"sitl: {len(names)} drones need {len(names)} ports, got {len(ports)}")
        self.server = CrtpServer(self.world, ports, host, tick_rate=tick_rate, broadcast_port=broadcast_port,
                                 link_rate=link_rate, auto_arming=auto_arming)
        self.names = list(names)

    @property
    def uris(self) -> list[str]:
        return self.server.uris

    @property
    def broadcast_uri(self) -> str | None:
        return self.server.broadcast_uri

    @property
    def address_ids(self) -> dict[str, int]:
        """drone name -> its id inside packed-pose broadcasts (the simulated address byte)."""
        return {n: fw.address_id for n, fw in zip(self.names, self.server.firmware)}

    def start(self) -> "Sitl":
        self.server.start()
        return self

    def stop(self) -> None:
        self.server.stop()

    def __enter__(self) -> "Sitl":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


class SitlMocap:
    """The sim's mocap (`sim.mocap.SimMocap`) for a running `Sitl`, as a `PoseSource` whose
    time stamps are on the station's wall clock (`time.monotonic`), read under the server
    lock; `close()` also stops the simulated Crazyflies."""

    def __init__(self, sitl: Sitl, bodies: dict[str, str] | None = None, config=None) -> None:
        from sim.mocap import SimMocap

        self.sitl = sitl
        self._body = bodies or {n: n for n in sitl.world.names}  # drone name -> rigid-body name
        self._mocap = SimMocap(sitl.world, list(sitl.world.names), config)

    def latest(self) -> dict:
        import time

        from drivers.base import Pose

        server = self.sitl.server
        with server.lock:
            poses = self._mocap.latest()
            offset = time.monotonic() - server.sim_time()
        return {self._body.get(n, n): Pose(p.t + offset, p.position, p.quaternion) for n, p in poses.items()}

    def close(self) -> None:
        self._mocap.close()
        self.sitl.stop()


def sitl_for_config(cfg) -> tuple[Sitl, SitlMocap]:
    """Start the simulated Crazyflies a station config's udp:// drones point at (same ports,
    `[sim]` physics, `[radio] sim_broadcast` as the broadcast port) and their mocap."""
    import re

    hosts, ports = set(), []
    for d in cfg.drones:
        m = re.match(r"^udp://([^:/]+):(\d+)$", d.uri)
        if d.driver != "crazyflie" or not m:
            raise ValueError(f"drone {d.name}: a simulated mocap needs every drone on a udp:// CRTP sim, got {d.uri!r}")
        hosts.add(m.group(1))
        ports.append(int(m.group(2)))
    if len(hosts) != 1:
        raise ValueError(f"all simulated Crazyflies must share one host, got {sorted(hosts)}")
    radio = cfg.radio if not isinstance(cfg.radio, dict) else None
    bcast = (radio.sim_broadcast if radio is not None else cfg.radio.get("sim_broadcast", "")) or ""
    m = re.match(r"^udp://[^:/]+:(\d+)$", bcast)
    sim_cfg = cfg.sim if not isinstance(cfg.sim, dict) else None
    names = [d.name for d in cfg.drones]
    starts = np.array([d.start for d in cfg.drones], dtype=float)
    sitl = Sitl(names, starts, sim_cfg, ports=ports, host=hosts.pop(),
                broadcast_port=int(m.group(1)) if m else None).start()
    return sitl, SitlMocap(sitl, {d.name: d.mocap_body or d.name for d in cfg.drones}, sim_cfg)
