"""Zenoh's own latency floor for the station's traffic: one tick's real messages, put again every
10 ms by a bare zenoh session, to the same outside subscriber (bus_listener.py).

Usage: python bus_burst.py PORT TICK.pickle SECONDS
TICK.pickle holds (keys, payloads) of one tick of the station (fleet telemetry, every pose, state
and setpoint, in the order the telemetry process puts them). The session and its publishers are
the station's own (`groundstation.bus.session.Bus` with the default `[bus]` on this port); nothing
else runs in it: no encoding, no recording, no control loop. The station benchmark runs it beside its own figures, so what the
station adds to the subscriber's latency can be told from what the bus costs on this machine.
"""
from __future__ import annotations

import pickle
import sys
import time

from groundstation.bus.config import BusSection
from groundstation.bus.session import Bus


def main() -> None:
    port, tick_file, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
    with open(tick_file, "rb") as f:
        keys, payloads = pickle.load(f)
    bus = Bus(BusSection(listen=[f"tcp/127.0.0.1:{port}"]))  # the station's own session set-up
    pubs = bus.declare_publishers(keys)
    print("ready", flush=True)
    sys.stdin.readline()  # the subscriber is linked: go
    t = time.monotonic()
    end = t + seconds
    ticks = 0
    while t < end:
        for pub, p in zip(pubs, payloads):
            pub.put(p)
        ticks += 1
        t += 0.01
        time.sleep(max(0.0, t - time.monotonic()))
    time.sleep(0.5)
    bus.close()
    print(f"sent {ticks}", flush=True)


if __name__ == "__main__":
    main()
