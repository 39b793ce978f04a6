"""`[bus]`: the Zenoh session's settings."""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Literal

_PREFIX = re.compile(r"^[A-Za-z0-9_-]+(/[A-Za-z0-9_-]+)*$")
# <protocol>/<host>:<port>, optionally ?metadata and #config; unix sockets: unixsock-stream/<path>
_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})([?#]\S*)?$")
_UNIXSOCK = re.compile(r"^unixsock-stream/\S+$")


def endpoint_problem(ep: str, listen: bool) -> str | None:
    """Why `ep` is not a usable Zenoh endpoint (None: it is). Listening may use port 0 (any free port)."""
    if _UNIXSOCK.match(ep):
        return None
    m = _ENDPOINT.match(ep)
    if not m:
        return f"endpoint {ep!r} must look like tcp/127.0.0.1:7447 (protocol/host:port)"
    port = int(m.group(3))
    if not (0 if listen else 1) <= port <= 65535:
        return f"endpoint {ep!r}: port {port} is outside {0 if listen else 1}..65535"
    return None


def zenoh_reason(exc: BaseException) -> str:
    """Zenoh's error for a refused setting, as one line (its message spans several, with a caret drawing)."""
    text = str(exc)
    m = re.search(r'Str\("([^"]*)"\)', text) or re.search(r'msg: "((?:[^"\\]|\\.)*)"', text)
    if m:
        text = m.group(1).encode().decode("unicode_escape", "replace")
        parts = [p.strip(" |=") for p in text.splitlines() if p.strip(" |^-=0123456789>")]
        text = parts[-1] if parts else text
    text = re.sub(r"\s+at \S+\.rs:\d+\.?$", "", " ".join(text.split()))  # zenoh's source location
    return text[:200]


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
        if not _PREFIX.match(self.prefix) or len(self.prefix) > 128:
            raise ValueError(f"prefix: {self.prefix!r} must be key chunks of letters, digits, _ or - separated by / "
                             "(at most 128 characters)")
        if self.mode == "client" and not self.connect:
            raise ValueError("connect: client mode needs at least one router endpoint, e.g. tcp/192.0.2.1:7447")
        for name, eps in (("listen", self.listen), ("connect", self.connect)):
            for k, ep in enumerate(eps):
                problem = endpoint_problem(ep, listen=name == "listen")
                if problem:
                    raise ValueError(f"{name}[{k}]: {problem}")
        if self.zenoh:
            import zenoh

            conf = zenoh.Config()
            for key, value in self.zenoh.items():
                try:
                    conf.insert_json5(key, value)
                except Exception as exc:  # zenoh's own error type: an unknown key or a bad json5 value
                    raise ValueError(f"zenoh.{key}: zenoh refuses {value!r}: {zenoh_reason(exc)}") from None
