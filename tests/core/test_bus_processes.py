"""Across processes on loopback: a command round trip, and recorder crash safety (kill -9)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from groundstation.app.config import BusSection
from groundstation.bus import messages as m
from groundstation.bus.session import Bus
from groundstation.core.errors import UserError
from groundstation.recording.reader import read_messages, summarize

SERVER = textwrap.dedent("""
    import sys, time
    from groundstation.bus.session import Bus
    from groundstation.app.config import BusSection
    from groundstation.bus import messages as m
    from groundstation.core.errors import UserError
    port = int(sys.argv[1])
    bus = Bus(BusSection(listen=[f"tcp/127.0.0.1:{port}"], prefix="t"))
    def handle(cmd, key):
        if cmd.action == "goto" and len(cmd.position) != 3:
            raise UserError("position must be 3 numbers")
        return m.Reply(True, f"{key.split('/')[-2]} {cmd.action}", {"pid": __import__('os').getpid()})
    bus.serve("t/drone/*/cmd", m.Command, handle)
    print("ready", flush=True)
    time.sleep(float(sys.argv[2]))
    bus.close()
""")


def client(port: int) -> Bus:
    return Bus(BusSection(listen=[], connect=[f"tcp/127.0.0.1:{port}"], prefix="t"), listen=[])


def wait_ready(proc: subprocess.Popen, timeout: float = 20.0) -> None:
    t0 = time.monotonic()
    line = proc.stdout.readline()
    assert line.strip() == "ready", f"server did not start: {line!r} {proc.stderr.read() if proc.poll() is not None else ''}"
    assert time.monotonic() - t0 < timeout


def test_command_round_trip_between_processes(port):
    proc = subprocess.Popen([sys.executable, "-c", SERVER, str(port), "30"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        wait_ready(proc)
        with client(port) as bus:
            deadline = time.monotonic() + 10
            while True:  # the connection to the peer takes a moment
                try:
                    reply = bus.request("t/drone/cf1/cmd", m.Command(action="takeoff"), timeout=1.0)
                    break
                except UserError:
                    assert time.monotonic() < deadline, "no reply from the server process"
            assert reply.ok and reply.message == "cf1 takeoff" and reply.data["pid"] == proc.pid
            bad = bus.request("t/drone/cf2/cmd", m.Command(action="goto", position=[1.0]), timeout=2.0)
            assert not bad.ok and "3 numbers" in bad.message
            wrong = bus.request("t/drone/cf2/cmd", m.ClockStatus(t=1.0), timeout=2.0)
            assert not wrong.ok and "expected 'gs.Command'" in wrong.message
    finally:
        proc.kill()
        proc.wait(timeout=10)


def test_request_without_station_times_out_cleanly(port):
    with client(port) as bus:
        t0 = time.monotonic()
        with pytest.raises(UserError, match="no reply"):
            bus.request("t/fleet/cmd", m.Command(action="estop"), timeout=0.3)
        assert time.monotonic() - t0 < 3.0


RECORDER = textwrap.dedent("""
    import sys, time
    from groundstation.recording.recorder import McapRecorder
    from groundstation.bus.keys import Keys
    from groundstation.bus import messages as m
    rec = McapRecorder(sys.argv[1], Keys("t"), flush_interval=0.5)
    print("ready", flush=True)
    i = 0
    while True:
        now = time.time_ns()
        rec.write("t/clock", m.encode(m.ClockStatus(t=i * 0.01)), now)
        i += 1
        time.sleep(0.01)
""")


def test_recorder_survives_kill_9(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", RECORDER, str(path)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    wait_ready(proc)
    time.sleep(3.0)
    killed_ns = time.time_ns()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    s = summarize(path)
    assert s.truncated  # no footer: the process never finished the file
    times = [t for _, t, _ in read_messages(path)]
    assert len(times) > 150  # ~3 s at 100 Hz, minus at most the last second
    assert (killed_ns - max(times)) / 1e9 < 1.0
    # every message present is in order and complete
    assert times == sorted(times)


def test_zenoh_config_defaults_and_overrides():
    import json as _json

    from groundstation.app.config import BusSection
    from groundstation.bus.session import zenoh_config

    conf = zenoh_config(BusSection())
    assert _json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert _json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert _json.loads(conf.get_json("transport/link/tx/queue/batching/time_limit")) == 0  # bursts not held back
    conf = zenoh_config(BusSection(zenoh={"transport/link/tx/queue/batching/time_limit": "2"}))
    assert _json.loads(conf.get_json("transport/link/tx/queue/batching/time_limit")) == 2  # the user's word wins
