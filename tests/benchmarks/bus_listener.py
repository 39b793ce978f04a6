"""Outside subscriber process for the station benchmark: counts telemetry, measures latency.

Usage: python bus_listener.py ENDPOINT PREFIX OUT.json SECONDS
Latency = receive wall time - the sample's Zenoh timestamp (set by the publishing session).
"""
from __future__ import annotations

import json
import sys
import threading
import time

import zenoh


def main() -> None:
    endpoint, prefix, out, seconds = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    counts: dict[str, int] = {"pose": 0, "state": 0, "setpoint": 0}
    lat: list[float] = []
    lock = threading.Lock()

    def on_sample(s: zenoh.Sample) -> None:
        now = time.time()
        topic = str(s.key_expr).rsplit("/", 1)[-1]
        ts = s.timestamp
        with lock:
            if topic in counts:
                counts[topic] += 1
            if ts is not None:
                lat.append(now - ts.get_time().timestamp())

    sub = session.declare_subscriber(f"{prefix}/drone/*/*", on_sample)
    print("ready", flush=True)
    time.sleep(seconds)
    sub.undeclare()
    session.close()
    with lock:
        lat.sort()
        p = lambda q: lat[min(len(lat) - 1, int(q * len(lat)))] if lat else float("nan")
        json.dump({"counts": counts, "samples": len(lat), "p50_ms": p(0.5) * 1e3, "p99_ms": p(0.99) * 1e3,
                   "max_ms": (lat[-1] if lat else float("nan")) * 1e3}, open(out, "w"))


if __name__ == "__main__":
    main()
