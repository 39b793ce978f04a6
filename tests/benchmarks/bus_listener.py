"""Outside subscriber process for the station benchmark: counts telemetry, measures latency.

Usage: python bus_listener.py ENDPOINT PREFIX OUT.json SECONDS
Latency = receive wall time - the sample's Zenoh timestamp (set by the publishing session).
One subscriber on the station's whole key space with a zenoh FIFO channel, drained by the main
thread with a blocking `recv` (it sleeps in zenoh, GIL released, while nothing is queued: no
polling loop of its own waking the machine 10,000 times a second; zenoh's receive thread never
waits for the GIL, as it would for a Python callback per sample). Per sample it notes the
receive time, looks the key's topic up in a dict and keeps the latency as 8 bytes in an array
(keeping the samples' key and timestamp objects for after the run grew the process by ~3 MB a
second: 2 GB in a 10-minute run, on a machine whose station it measures). At the end a
timer puts a stop sample on the listener's own session (session-local: the station never sees
it), which ends the `recv` loop.
"""
from __future__ import annotations

import json
import sys
import threading
import time
from array import array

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
    counts = [0] * len(TOPICS)
    lat = [array("d") for _ in TOPICS]  # 8 bytes a sample (the samples themselves: ~200 bytes each)
    topic_ids: dict[str, int] = {}  # key -> index in TOPICS, -1 for the station's other keys
    stop_key = f"{prefix}/listener/stop"
    timer = threading.Timer(seconds, lambda: session.put(stop_key, b"", allowed_destination=zenoh.Locality.SESSION_LOCAL))
    now, recv = time.time, sub.recv
    print("ready", flush=True)
    timer.start()
    while True:
        s = recv()
        r = now()
        k = str(s.key_expr)
        j = topic_ids.get(k)
        if j is None:
            t = topic_of(k, prefix)
            j = topic_ids[k] = TOPICS.index(t) if t is not None else -1
        stamp = s.timestamp
        if stamp is None:
            if k == stop_key:  # (the station's samples carry timestamps)
                break
            if j >= 0:
                counts[j] += 1
            continue
        if j >= 0:
            counts[j] += 1
            lat[j].append(r - stamp.get_time_as_ntp64().as_secs_f64())
    timer.join()
    sub.undeclare()
    session.close()
    by_topic = {t: np.frombuffer(a, dtype=float) if len(a) else np.zeros(0) for t, a in zip(TOPICS, lat)}
    a = np.concatenate(list(by_topic.values()))
    q = (lambda a, p: float(np.percentile(a, p) * 1e3) if len(a) else float("nan"))
    json.dump({"counts": dict(zip(TOPICS, counts)), "samples": int(len(a)), "p50_ms": q(a, 50), "p99_ms": q(a, 99),
               "max_ms": q(a, 100),
               # by topic: a tick's burst goes out fleet telemetry first, then poses, states, setpoints
               "p99_by_topic_ms": {t: q(v, 99) for t, v in by_topic.items()}},
              open(out, "w"))


if __name__ == "__main__":
    main()
