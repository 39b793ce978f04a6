"""Shared fixtures: a spy world recording what the simulated firmware forwards, and a
capture object standing in for cflib's Crazyflie at the packet boundary."""
from __future__ import annotations

import numpy as np
import pytest


class SpyWorld:
    """Records every inbox call; readouts are fixed arrays (no physics)."""

    def __init__(self, n: int) -> None:
        self.calls: list[tuple] = []
        self.positions = np.zeros((n, 3))
        self.velocities = np.zeros((n, 3))
        self.yaws = np.zeros(n)
        self.battery_v = np.full(n, 4.1)
        self.t = 0.0

    def onboard_state(self, i: int) -> str:
        return "ready"

    def advance(self, t: float) -> None:
        self.t = t

    def __getattr__(self, name: str):
        if name.startswith("send_"):
            return lambda i, *args: self.calls.append((name, i, *args))
        raise AttributeError(name)


class PacketCapture:
    """What cflib's Commander/Localization need from a Crazyflie: send_packet and the protocol version."""

    def __init__(self, version: int = 10) -> None:
        self.packets: list[bytes] = []
        self._version = version
        self.platform = self

    def get_protocol_version(self) -> int:
        return self._version

    def send_packet(self, pk, *args, **kwargs) -> None:
        self.packets.append(bytes((pk.header,)) + bytes(pk.data))


@pytest.fixture
def spy_world():
    return SpyWorld


@pytest.fixture
def capture():
    return PacketCapture
