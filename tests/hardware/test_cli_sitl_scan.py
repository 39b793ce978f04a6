"""`groundstation sitl` serves CRTP sims that cflib can use; `groundstation scan` finds them."""
from __future__ import annotations

import re
import subprocess
import sys
import time

import pytest

from groundstation.app.cli import main
from groundstation.app.commands.scan import probe_udp
from sim.crtp import CrtpServer, free_udp_ports

pytestmark = pytest.mark.timeout(60)


def test_scan_finds_exactly_the_running_sims(spy_world, capsys):
    ports = free_udp_ports(4)
    server = CrtpServer(spy_world(2), ports[:2]).start()
    try:
        assert probe_udp("127.0.0.1", sorted(ports), 0.3) == [f"udp://127.0.0.1:{p}" for p in sorted(ports[:2])]
        assert main(["scan", "--no-radio", "--udp-ports", ",".join(map(str, ports))]) == 0
        out = capsys.readouterr().out
        assert f"udp://127.0.0.1:{ports[0]}" in out and f"udp://127.0.0.1:{ports[1]}" in out
        assert f"udp://127.0.0.1:{ports[2]}" not in out and "2 simulated Crazyflie(s)" in out
    finally:
        server.stop()


def test_scan_rejects_bad_ranges(capsys):
    assert main(["scan", "--no-radio", "--udp-ports", "9-x"]) == 2
    assert "--udp-ports" in capsys.readouterr().err


def test_sitl_command_serves_cflib(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "groundstation", "sitl", "--drones", "2", "--port", "0",
                             "--duration", "8", "--start", "0.5,0.5", "--start", "2,1.25"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        uris, lines = [], []
        deadline = time.monotonic() + 30
        while len(uris) < 2 and time.monotonic() < deadline:
            line = proc.stdout.readline()
            lines.append(line)
            uris += re.findall(r"udp://127\.0\.0\.1:\d+", line) if line.startswith("cf") else []
        assert len(uris) == 2
        assert "start 0.5,0.5" in lines[0] and "start 2,1.25" in lines[1]
        from cflib.crazyflie import Crazyflie
        from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

        from drivers.crazyflie import init_cflib

        init_cflib()
        with SyncCrazyflie(uris[1], cf=Crazyflie(rw_cache=str(tmp_path))) as scf:
            assert scf.cf.param.get_value("stabilizer.controller") == "1"
            assert scf.cf.platform.get_protocol_version() >= 4
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == 0, err
        assert "stopped after" in out
    finally:
        proc.kill()


def test_sitl_refuses_bad_arguments(capsys):
    assert main(["sitl", "--drones", "0"]) == 2
    assert "--drones" in capsys.readouterr().err
    assert main(["sitl", "--drones", "2", "--port", "0", "--start", "1,1"]) == 2
    assert "--start: give one per drone: 2 drones, 1 --start values" in capsys.readouterr().err
    assert main(["sitl", "--drones", "1", "--port", "0", "--start", "1;1"]) == 2
    assert "is not X,Y" in capsys.readouterr().err
    assert main(["sitl", "--drones", "2", "--port", "0", "--start", "1,1", "--start", "1.05,1"]) == 2
    assert "start closer than" in capsys.readouterr().err
