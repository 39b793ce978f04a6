"""A simulated Crazyflie on cflib's UDP CRTP link (see `server.CrtpServer`)."""
from .firmware import LOGS, PARAMS, SimFirmware
from .server import CrtpServer, free_udp_ports

__all__ = ["CrtpServer", "SimFirmware", "free_udp_ports", "LOGS", "PARAMS"]
