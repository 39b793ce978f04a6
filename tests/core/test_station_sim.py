"""End to end in simulation: the demo flies to completion and its recording reads back;
a station process serves commands from the CLI over Zenoh; commands take effect in one tick."""
from __future__ import annotations

import re
import subprocess
import sys
import time

import numpy as np
import pytest

from groundstation.app.cli import main
from groundstation.app.config import load_config
from groundstation.app.station import Station
from groundstation.bus import messages as m
from groundstation.loop.statemachine import State
from groundstation.recording.reader import read_messages, summarize


@pytest.mark.timeout(600)
def test_demo_flies_and_records(tmp_path, port, capsys):
    rc = main(["demo", "config/demo.toml", "--pattern", "--no-console", "--listen", f"tcp/127.0.0.1:{port}", "--recording-dir", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "demo done" in out
    files = list(tmp_path.glob("*.mcap"))
    assert len(files) == 1
    s = summarize(files[0])
    assert not s.truncated
    for name in ["cf1", "cf2", "cf3", "cf4"]:
        assert s.counts[f"gs/drone/{name}/pose"] > 1000
        assert s.counts[f"gs/drone/{name}/path"] >= 6  # takeoff, 4 legs, land
    states = [m.decode(m.DroneState, p).state for _, _, p in read_messages(files[0], {"gs/drone/cf1/state"})]
    assert states[0] in ("idle", "taking_off") and "flying" in states and states[-1] == "idle"
    assert main(["info", str(files[0])]) == 0
    info = capsys.readouterr().out
    assert "gs/drone/cf1/pose" in info and "gs.DronePose" in info
    sep = float(re.search(r"min separation ([0-9.]+) m", out).group(1))
    assert sep > 0.25


def small_station(tmp_path, port, n=2):
    cfg_text = f"""
[station]
rate = 100.0
[arena]
size = [4.0, 4.0]
resolution = 0.05
[bus]
listen = ["tcp/127.0.0.1:{port}"]
[recording]
folder = "{tmp_path}"
""" + "".join(f"[[drone]]\nname = \"cf{k + 1}\"\nstart = [{0.5 + k}, 0.5, 0.0]\n" for k in range(n))
    p = tmp_path / "small.toml"
    p.write_text(cfg_text)
    return p


def test_commands_take_effect_within_one_tick(tmp_path, port):
    cfg = load_config(small_station(tmp_path, port))
    st = Station(cfg, "small", bus=False, record=False)
    f = st.fleet
    try:
        st.start()
        assert f.states == [State.IDLE, State.IDLE]
        f.takeoff(0)
        st.run(lambda fl: fl.states[0] == State.HOVERING, max_time=20)
        assert abs(st.backend.world.positions[0, 2] - cfg.station.takeoff_height) < 0.05
        with pytest.raises(ValueError, match="cannot takeoff while hovering"):
            f.takeoff(0)
        f.goto(0, np.array([2.5, 2.5, 0.8]))
        st.run(lambda fl: fl.states[0] == State.HOVERING, max_time=30)
        assert np.linalg.norm(st.backend.world.positions[0] - [2.5, 2.5, 0.8]) < 0.08
        # estop from another thread: motors off within one tick of being applied
        import threading
        result = {}
        threading.Thread(target=lambda: result.setdefault(
            "r", f.submit(lambda: st.fleet_command(m.Command(action="estop")))), daemon=True).start()
        deadline = time.monotonic() + 5
        while f._pending.empty():
            assert time.monotonic() < deadline
            time.sleep(0.001)
        ticks0 = f.tick_count
        st.run(lambda fl: fl.states[0] == State.EMERGENCY, max_time=1)
        assert f.tick_count - ticks0 <= 1
        assert st.backend.world.onboard_state(0) != "flying"
        time.sleep(0.1)
        assert result["r"].ok and "stopped" in result["r"].message
    finally:
        st.shutdown()


@pytest.mark.timeout(300)
def test_station_process_serves_cli_commands(tmp_path, port):
    cfg = small_station(tmp_path, port)
    proc = subprocess.Popen([sys.executable, "-m", "groundstation", "run", str(cfg), "--no-record"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert "station running" in line, proc.stderr.read() if proc.poll() is not None else line
        ep = ["--connect", f"tcp/127.0.0.1:{port}"]

        def cli(*args):
            r = subprocess.run([sys.executable, "-m", "groundstation", *args, *ep], capture_output=True, text=True, timeout=30)
            return r.returncode, r.stdout + r.stderr

        deadline = time.monotonic() + 15
        while True:  # until the station's queryables are up
            rc, out = cli("cmd", "takeoff", "cf1")
            if rc == 0 or "cannot takeoff while" in out or time.monotonic() > deadline:
                break  # (on a loaded machine an attempt may time out in the CLI yet take effect)
            time.sleep(0.3)
        assert (rc == 0 and "taking off" in out) or re.search(r"cannot takeoff while (taking_off|hovering)", out), out
        rc, out = cli("cmd", "takeoff", "cf1")
        assert rc == 1 and "cannot takeoff while" in out
        rc, out = cli("cmd", "goto", "cf9", "1", "1", "1")
        assert rc == 1 and "unknown drone 'cf9'" in out
        rc, out = cli("cmd", "goto", "cf2", "1", "1")
        assert rc == 2 and "3 numbers" in out
        time.sleep(2.0)
        rc, out = cli("status")
        assert rc == 0 and "cf1" in out and ("hovering" in out or "taking_off" in out), out
        rc, out = cli("cmd", "estop")
        assert rc == 0 and "stopped" in out
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
    assert proc.returncode == 0, proc.stderr.read()


def test_recording_carries_the_foxglove_view(tmp_path, port):
    cfg = load_config(small_station(tmp_path, port))
    st = Station(cfg, "small", bus=False, record=True, recording_dir=str(tmp_path))
    try:
        st.start()
        st.fleet.takeoff(0)
        st.run(lambda fl: fl.states[0] == State.HOVERING, max_time=20)
    finally:
        st.shutdown()
    s = summarize(st.recording)
    assert s.schemas["/drones/cf1/pose"] == "foxglove.PoseInFrame"
    assert s.schemas["/tf"] == "foxglove.FrameTransform"
    assert s.schemas["/scene/arena"] == "foxglove.SceneUpdate"
    # poses decimated to 10 Hz of station time, raw poses at the full 100 Hz
    assert s.counts["gs/drone/cf1/pose"] > 8 * s.counts["/drones/cf1/pose"] > 0


@pytest.mark.timeout(300)
def test_sim_crash_watchdog_and_dropout_are_recorded(tmp_path, port):
    from sim.config import FaultSpec

    cfg = load_config(small_station(tmp_path, port, n=3))
    st = Station(cfg, "small", listen=[f"tcp/127.0.0.1:{port}"], record=True, recording_dir=str(tmp_path))
    try:
        st.start()
        for i in range(3):
            st.fleet.takeoff(i)
        st.run(lambda fl: all(s == State.HOVERING for s in fl.states), max_time=20)
        # settle: a drone that loses its link mid-overshoot keeps the thrust it had (the firmware
        # keeps Z as it is) and may sink to the floor before the 2 s cut; a settled one holds height
        t_hover = st.clock.now()
        st.run(lambda fl: st.clock.now() - t_hover > 2.0)
        w, t = st.backend.world, st.clock.now()
        w.inject(FaultSpec("mocap_dropout", "cf1", at=t, duration=0.1))
        w.inject(FaultSpec("link_loss", "cf2", at=t, duration=8.0))  # setpoints stop: the watchdog cuts
        w.inject(FaultSpec("motor_failure", "cf3", at=t, magnitude=1.0))  # falls: a crash
        st.run(lambda fl: st.clock.now() - t > 6.5)
    finally:
        st.shutdown()
    kinds = {m.decode(m.Alert, p).kind for _, _, p in read_messages(st.recording, {"gs/alerts"})}
    # the watchdog levels out after 0.5 s without setpoints and cuts the motors after 2 s
    missing = {"sim.mocap_dropout", "sim.watchdog_level", "sim.watchdog_cut", "sim.crash"} - kinds
    assert not missing, " ".join(sorted(kinds))
    alerts = [(t_rec, m.decode(m.Alert, p)) for t_rec, _, p in read_messages(st.recording, {"gs/alerts"})]
    cut = [a for _, a in alerts if a.kind == "sim.watchdog_cut"]
    level = [a for _, a in alerts if a.kind == "sim.watchdog_level"]
    assert cut[0].drone == level[0].drone == "cf2"
    assert cut[0].t - level[0].t == pytest.approx(1.5, abs=0.05)
