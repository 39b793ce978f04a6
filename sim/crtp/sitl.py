"""Software in the loop: N simulated Crazyflies (one SimWorld) served on CRTP/UDP links.

`Sitl(names, starts)` builds the world and a `CrtpServer` (one port per drone plus a
broadcast port for packed poses) and runs them in real time; `uris` are what cflib (and
`drivers.crazyflie.CrazyflieDriver`) connect to. The world is the same physics and
firmware model the in-process sim driver flies.
"""
from __future__ import annotations

import math

import numpy as np

from .server import CrtpServer, free_udp_ports

DEFAULT_PORT = 19850  # cflib's UDP scan probes 19850..19859


def grid_starts(n: int, spacing: float = 0.5, origin: tuple[float, float] = (0.5, 0.5)) -> np.ndarray:
    """(n, 3) floor positions on a square grid `spacing` metres apart."""
    cols = max(1, math.ceil(math.sqrt(n)))
    k = np.arange(n)
    return np.stack([origin[0] + spacing * (k % cols), origin[1] + spacing * (k // cols), np.zeros(n)], axis=1)


class Sitl:
    """A running set of simulated Crazyflies; `with Sitl(...) as s:` starts and stops it."""

    def __init__(self, names: list[str], starts: np.ndarray, sim_config=None, ports: list[int] | None = None,
                 host: str = "127.0.0.1", broadcast_port: int | None = 0, tick_rate: float = 100.0,
                 seed: int | None = None) -> None:
        from sim.world import SimWorld

        self.world = SimWorld(list(names), np.asarray(starts, dtype=float), sim_config, seed=seed)
        self.world.advance(self.world.dt)  # compile the physics kernel before any link is up
        ports = list(ports) if ports is not None else free_udp_ports(len(names), host)
        if len(ports) != len(names):
            raise ValueError(f"sitl: {len(names)} drones need {len(names)} ports, got {len(ports)}")
        self.server = CrtpServer(self.world, ports, host, tick_rate=tick_rate, broadcast_port=broadcast_port)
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
