"""Outside subscriber process for the station benchmark: counts telemetry, measures latency.

Usage: python bus_listener.py ENDPOINT PREFIX OUT.json SECONDS
Latency = receive wall time - the sample's Zenoh timestamp (set by the publishing session).
Samples go through zenoh FIFO channels (one per topic) that the main thread drains (zenoh's receive
thread never waits for the GIL, as it does for a Python callback per sample); it only
notes the receive time and keeps the timestamp (a burst of 150 samples a tick is handled
one after another, so per-sample work adds to the later samples' latency); conversion and
statistics happen after the run.
"""
from __future__ import annotations

import json
import sys
import time

import numpy as np
import zenoh

TOPICS = ("pose", "state", "setpoint", "telemetry")
KEYS = {"pose": "drone/*/pose", "state": "drone/*/state", "setpoint": "drone/*/setpoint", "telemetry": "fleet/telemetry"}


def main() -> None:
    endpoint, prefix, out, seconds = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    received: dict[str, list[float]] = {t: [] for t in TOPICS}
    stamps: dict[str, list] = {t: [] for t in TOPICS}

    fifo = zenoh.handlers.FifoChannel
    subs = [(session.declare_subscriber(f"{prefix}/{KEYS[t]}", fifo(1 << 20)), received[t].append, stamps[t].append)
            for t in TOPICS]  # one per topic: no key parsing per sample
    now = time.time
    print("ready", flush=True)
    end = now() + seconds
    while now() < end:
        idle = True
        for sub, rec, stamp in subs:
            s = sub.try_recv()
            while s is not None:
                rec(now())
                stamp(s.timestamp)
                idle = False
                s = sub.try_recv()
        if idle:
            time.sleep(0.0001)  # nothing queued: poll again in 0.1 ms
    for sub, _, _ in subs:
        sub.undeclare()
    session.close()
    lat = np.concatenate([np.array([r - s.get_time_as_ntp64().as_secs_f64()
                                    for r, s in zip(received[t], stamps[t]) if s is not None]) for t in TOPICS])
    q = (lambda p: float(np.percentile(lat, p) * 1e3)) if len(lat) else (lambda p: float("nan"))
    json.dump({"counts": {t: len(received[t]) for t in TOPICS}, "samples": int(len(lat)), "p50_ms": q(50),
               "p99_ms": q(99), "max_ms": q(100)}, open(out, "w"))


if __name__ == "__main__":
    main()
