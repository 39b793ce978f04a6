"""Outside subscriber process for the station benchmark: counts telemetry, measures latency.

Usage: python bus_listener.py ENDPOINT PREFIX OUT.json SECONDS
Latency = receive wall time - the sample's Zenoh timestamp (set by the publishing session).
One subscriber on the station's whole key space with a zenoh FIFO channel, drained by the main
thread with a blocking `recv` (it sleeps in zenoh, GIL released, while nothing is queued: no
polling loop of its own waking the machine 10,000 times a second; zenoh's receive thread never
waits for the GIL, as it would for a Python callback per sample). Per sample it only notes the
receive time, the key and the timestamp (a burst of 150 samples a tick is handled one after
another, so per-sample work adds to the later samples' latency); sorting by topic, conversion
and statistics happen after the run. At the end a timer puts a stop sample on the listener's own
session (session-local: the station never sees it), which ends the `recv` loop.
"""
from __future__ import annotations

import json
import sys
import threading
import time

import numpy as np
import zenoh

TOPICS = ("pose", "state", "setpoint", "telemetry")


def topic_of(key: str, prefix: str) -> str | None:
    """The benchmark's topic of a key: `<prefix>/drone/<name>/{pose,state,setpoint}` or
    `<prefix>/fleet/telemetry`; None for the station's other keys."""
    parts = key[len(prefix) + 1:].split("/") if key.startswith(prefix + "/") else []
    if len(parts) == 3 and parts[0] == "drone" and parts[2] in TOPICS[:3]:
        return parts[2]
    if parts == ["fleet", "telemetry"]:
        return "telemetry"
    return None


def main() -> None:
    endpoint, prefix, out, seconds = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    sub = session.declare_subscriber(f"{prefix}/**", zenoh.handlers.FifoChannel(1 << 20))
    received: list[float] = []
    keys: list = []
    stamps: list = []
    stop_key = f"{prefix}/listener/stop"
    timer = threading.Timer(seconds, lambda: session.put(stop_key, b"", allowed_destination=zenoh.Locality.SESSION_LOCAL))
    now, rec, key, stamp, recv = time.time, received.append, keys.append, stamps.append, sub.recv
    print("ready", flush=True)
    timer.start()
    while True:
        s = recv()
        rec(now())
        key(s.key_expr)
        stamp(s.timestamp)
        if s.timestamp is None and str(s.key_expr) == stop_key:  # (the station's samples carry timestamps)
            break
    timer.join()
    sub.undeclare()
    session.close()
    counts = dict.fromkeys(TOPICS, 0)
    lat: dict[str, list[float]] = {t: [] for t in TOPICS}
    for r, k, s in zip(received, keys, stamps):
        t = topic_of(str(k), prefix)
        if t is None:
            continue
        counts[t] += 1
        if s is not None:
            lat[t].append(r - s.get_time_as_ntp64().as_secs_f64())
    a = np.concatenate([np.array(v) for v in lat.values()])
    q = (lambda a, p: float(np.percentile(a, p) * 1e3) if len(a) else float("nan"))
    json.dump({"counts": counts, "samples": int(len(a)), "p50_ms": q(a, 50), "p99_ms": q(a, 99), "max_ms": q(a, 100),
               # by topic: a tick's burst goes out fleet telemetry first, then poses, states, setpoints
               "p99_by_topic_ms": {t: q(np.array(v), 99) for t, v in lat.items()}},
              open(out, "w"))


if __name__ == "__main__":
    main()
