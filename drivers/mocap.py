"""Motion capture over the `motioncapture` library (OptiTrack, Vicon, Qualisys, VRPN, mock).

`MocapPoseSource` runs the library's blocking `waitForNextFrame()` in a thread (it releases
the GIL), stamps each frame with the injected clock on arrival (the Python binding carries
no system timestamp), and keeps the newest pose of every configured rigid body, keyed by
body name as the config maps them to drones (`mocap_body`, the report's "Trackable ID").
A body absent from frames (or reported with NaN, as occluded bodies are) for longer than
`dropout` seconds is reported dropped; bodies the system tracks but the config does not
name are reported too (the usual cause: a misnamed body). The frame rate is measured over
the last second.
"""
from __future__ import annotations

import collections
import logging
import math
import re
import socket
import struct
import threading
import time
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from drivers.base import Pose

log = logging.getLogger(__name__)

KINDS = ("optitrack", "vicon", "qualisys", "vrpn", "mock")


@dataclass(frozen=True)
class MocapHealth:
    """What the station shows and the pre-flight check reads."""

    frame_rate: float  # Hz over the last second
    frames: int
    dropped: list[str]  # configured bodies not seen for longer than `dropout` (or never)
    never_seen: list[str]
    unexpected: list[str]  # tracked by the system but not in the config
    age: dict[str, float]  # s since each configured body was last seen (inf: never)


class MocapConnection(Protocol):
    """What the pose source uses of a `motioncapture` connection."""

    def waitForNextFrame(self) -> None:
        """Block until the next frame has arrived."""

    @property
    def rigidBodies(self) -> dict:
        """{name: rigid body with .position (3,) and .rotation .x .y .z .w} of the latest frame."""


def _library_connect(kind: str, options: dict[str, str]) -> MocapConnection:
    import motioncapture

    return motioncapture.connect(kind, options)


CONNECT_TIMEOUT_S = 5.0  # the library's connect blocks for minutes on a host that does not answer
_HINTS = {"optitrack": "Motive running with NatNet streaming on (Up Axis Z)", "vicon": "the Vicon DataStream server "
          "running", "qualisys": "QTM running with real-time output", "vrpn": "the VRPN server running"}


# where each system's server answers first: the library's own connect holds the GIL while it waits
# (minutes for a silent host), so a probe with a timeout comes first; "host:port" overrides the port
PROBES = {"optitrack": ("udp", 1510), "vicon": ("tcp", 801), "qualisys": ("tcp", 22222), "vrpn": ("tcp", 3883)}
NAT_CONNECT = struct.pack("<HH", 0, 5) + b"Ping\0"  # NatNet: a connect request, answered with the server info


def probe_server(kind: str, host: str, timeout: float) -> None:
    """Raise ConnectionError (one line, what to check) unless the mocap server of `kind` at `host`
    answers within `timeout` s: a TCP connect, or for OptiTrack a NatNet connect request on the
    command port (UDP) that Motive answers."""
    if kind not in PROBES or not host:
        return
    proto, port = PROBES[kind]
    name = host
    m = re.match(r"^(\[[^\]]+\]|[^:]+):(\d{1,5})$", host)
    if m:
        name, port = m.group(1).strip("[]"), int(m.group(2))
    where = f"mocap {kind} at {host}"
    hint = _HINTS.get(kind, "its server running")
    try:
        info = socket.getaddrinfo(name, port, type=socket.SOCK_DGRAM if proto == "udp" else socket.SOCK_STREAM)[0]
    except (socket.gaierror, UnicodeError) as exc:
        raise ConnectionError(f"{where}: cannot resolve the host ({exc.args[-1] if exc.args else exc}): "
                              "check [mocap] host") from None
    family, stype, _, _, addr = info
    with socket.socket(family, stype) as sock:
        sock.settimeout(timeout)
        try:
            if proto == "tcp":
                sock.connect(addr)
                return
            sock.connect(addr)
            sock.send(NAT_CONNECT)
            sock.recv(2048)
            return
        except socket.timeout:
            raise ConnectionError(f"{where}: no answer within {timeout:g} s on {proto} port {port}: is the host right "
                                  f"([mocap] host), on this network, with {hint}? ([mocap] connect_timeout sets "
                                  "the wait)") from None
        except ConnectionRefusedError:
            raise ConnectionError(f"{where}: refused on {proto} port {port} (no server there): is it the right host, "
                                  f"with {hint}?") from None
        except OSError as exc:
            raise ConnectionError(f"{where}: cannot reach it ({exc.strerror or exc}): check [mocap] host and the "
                                  "network") from None


def _connect_within(connect: Callable[[str, dict[str, str]], MocapConnection], kind: str, opts: dict[str, str],
                    host: str, timeout: float) -> MocapConnection:
    """`connect(kind, opts)` in a helper thread, given up after `timeout` s with a ConnectionError
    saying what to check (the helper stays blocked in the library until it returns, harmlessly:
    nothing keeps the connection it may make late)."""
    result: list = []
    done = threading.Event()

    def attempt() -> None:
        try:
            result.append(connect(kind, opts))
        except Exception as exc:  # the library's own error types
            result.append(exc)
        done.set()

    threading.Thread(target=attempt, name=f"mocap-connect-{kind}", daemon=True).start()
    where = f"mocap {kind} at {host or '-'}"
    if not done.wait(timeout):
        raise ConnectionError(f"{where}: no answer within {timeout:g} s: is the host right ([mocap] host), on this "
                              f"network, with {_HINTS.get(kind, 'its server running')}? ([mocap] connect_timeout "
                              "sets the wait)")
    out = result[0]
    if isinstance(out, Exception):
        first = (str(out).strip().splitlines() or [type(out).__name__])[0][:160]
        raise ConnectionError(f"{where}: cannot connect: {first}")
    return out


class MocapPoseSource:
    """`PoseSource` for a motion-capture system; `bodies` maps drone name -> rigid-body name."""

    def __init__(self, kind: str, host: str, bodies: dict[str, str], options: dict[str, str] | None = None,
                 dropout: float = 0.1, clock: Callable[[], float] = time.monotonic,
                 connect: Callable[[str, dict[str, str]], MocapConnection] = _library_connect,
                 connect_timeout: float = CONNECT_TIMEOUT_S) -> None:
        if kind not in KINDS:
            raise ValueError(f"mocap kind {kind!r} is not one of {', '.join(KINDS)}")
        opts = {k: str(v) for k, v in (options or {}).items()}
        if host:
            opts.setdefault("hostname", host)
        self.kind = kind
        self.bodies = dict(bodies)
        self._wanted = set(bodies.values())
        self.dropout = dropout
        self._clock = clock
        self._lock = threading.Lock()
        self._poses: dict[str, Pose] = {}
        self._seen: dict[str, float] = {}
        self._unexpected: set[str] = set()
        self._frame_times: collections.deque = collections.deque()
        self._frames = 0
        self._reported: set[str] = set()
        self._stop = threading.Event()
        self.error: str = ""
        if connect is _library_connect:
            probe_server(kind, host, connect_timeout)
        self._mc = _connect_within(connect, kind, opts, host, connect_timeout)
        self._t_start = clock()
        self._thread = threading.Thread(target=self._run, name=f"mocap-{kind}", daemon=True)
        self._thread.start()

    # ---- frames -----------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._mc.waitForNextFrame()
                rigid = self._mc.rigidBodies
            except Exception as exc:  # the mocap stream broke: report it, keep the last poses
                self.error = str(exc)
                log.error("mocap %s: %s", self.kind, exc)
                self._stop.wait(0.5)
                continue
            self.ingest(self._clock(), rigid)

    def ingest(self, t: float, rigid: dict) -> None:
        """One frame: {name: rigid body with .position (3,) and .rotation .x .y .z .w}."""
        with self._lock:
            self._frames += 1
            self._frame_times.append(t)
            while self._frame_times and t - self._frame_times[0] > 1.0:
                self._frame_times.popleft()
            for name, rb in rigid.items():
                if name not in self._wanted:
                    self._unexpected.add(name)
                    continue
                p = np.array(rb.position, dtype=float).reshape(3)
                r = rb.rotation
                q = np.array([r.x, r.y, r.z, r.w], dtype=float)
                if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))) or np.linalg.norm(q) < 0.5:
                    continue  # occluded: treat as absent
                self._poses[name] = Pose(t=t, position=p, quaternion=q / np.linalg.norm(q))
                self._seen[name] = t
        self._log_changes(t)

    def _log_changes(self, t: float) -> None:
        dropped = set(self.health(t).dropped) - set(self.health(t).never_seen)
        for b in dropped - self._reported:
            log.warning("mocap: rigid body %r dropped (not tracked for %.2f s)", b, t - self._seen[b])
        for b in self._reported - dropped:
            log.warning("mocap: rigid body %r tracked again", b)
        self._reported = dropped

    # ---- PoseSource -------------------------------------------------------------------
    def latest(self) -> dict[str, Pose]:
        with self._lock:
            return dict(self._poses)

    def by_drone(self) -> dict[str, Pose]:
        """Latest pose per drone name (via the config's body mapping)."""
        poses = self.latest()
        return {d: poses[b] for d, b in self.bodies.items() if b in poses}

    def health(self, now: float | None = None) -> MocapHealth:
        now = self._clock() if now is None else now
        with self._lock:
            times = list(self._frame_times)
            age = {b: now - self._seen[b] if b in self._seen else math.inf for b in sorted(self._wanted)}
            unexpected = sorted(self._unexpected)
            frames = self._frames
        rate = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 and times[-1] > times[0] else 0.0
        return MocapHealth(frame_rate=rate, frames=frames,
                           dropped=[b for b, a in age.items() if a > self.dropout],
                           never_seen=[b for b, a in age.items() if math.isinf(a)],
                           unexpected=unexpected, age=age)

    @property
    def frame_rate(self) -> float:
        return self.health().frame_rate

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=0.5)  # waitForNextFrame may block until the next frame
