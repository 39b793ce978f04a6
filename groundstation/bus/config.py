"""`[bus]`: the Zenoh session's settings."""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Literal


@dataclass(frozen=True)
class BusSection:
    """`[bus]`: the Zenoh session. Defaults: peer, loopback only, no multicast scouting."""

    mode: Literal["peer", "client"] = "peer"
    listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    connect: list[str] = field(default_factory=list)
    prefix: str = "gs"
    multicast_scouting: bool = False
    timestamping: bool = True  # stamp every sample with the publisher's clock (latency, ordering)
    zenoh: dict[str, str] = field(default_factory=dict)  # extra zenoh config: json5 key -> json5 value

    def validate(self) -> None:
        if not re.match(r"^[A-Za-z0-9_-]+(/[A-Za-z0-9_-]+)*$", self.prefix):
            raise ValueError(f"prefix: {self.prefix!r} must be key chunks of letters, digits, _ or - separated by /")
        if self.mode == "client" and not self.connect:
            raise ValueError("connect: client mode needs at least one router endpoint, e.g. tcp/192.0.2.1:7447")
        for ep in [*self.listen, *self.connect]:
            if not re.match(r"^(tcp|udp|tls|quic|unixsock-stream|ws)/\S+$", ep):
                raise ValueError(f"listen: endpoint {ep!r} must look like tcp/127.0.0.1:7447")
