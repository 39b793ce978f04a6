"""A simulated Crazyflie on cflib's UDP CRTP link (see `server.CrtpServer`)."""
from sim.crtp.firmware import LOGS, PARAMS, SimFirmware
from sim.crtp.server import CrtpServer, free_udp_ports

__all__ = ["CrtpServer", "SimFirmware", "free_udp_ports", "LOGS", "PARAMS"]
