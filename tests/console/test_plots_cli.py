"""`groundstation plot` on a recording, and `groundstation console` / `foxglove` as separate bus clients."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import urllib.request

import numpy as np
from websockets.sync.client import connect

from groundstation.app.cli import main
from groundstation.bus import messages as m
from groundstation.bus.keys import Keys
from groundstation.bus.regions import ArenaMap, Regions
from groundstation.recording.plots import load_run, waiting_times
from groundstation.recording.recorder import McapRecorder
from tests.conftest import free_port


def synthetic_recording(path, n_ticks: int = 300):
    rec = McapRecorder(path, Keys("gs"))
    ns = lambda t: 1_000_000_000 + int(t * 1e9)  # noqa: E731
    rec.write("gs/group/arena", m.encode(ArenaMap(t=0.0, size=[4.0, 4.0], resolution=0.1, obstacles=[[[1.8, 1.8], [2.2, 2.2]]])), ns(0))
    z1 = np.zeros((40, 40), int)
    z1[20:] = 1
    rec.write("gs/group/regions", m.encode(Regions.from_arrays(0.0, z1, None, 0.1, ["cf1", "cf2"])), ns(0))
    for k in range(n_ticks):
        t = k * 0.01
        for i, name in enumerate(("cf1", "cf2")):
            p = [0.5 + i * 2 + t, 0.5 + t, 0.5 if k > 20 else 0.02 * k]
            rec.write(f"gs/drone/{name}/pose", m.encode(m.DronePose(t=t, name=name, position=p, velocity=[0.0] * 3, yaw=0.0,
                                                                     quaternion=[0.0, 0.0, 0.0, 1.0])), ns(t))
            rec.write(f"gs/drone/{name}/state", m.encode(m.DroneState(
                t=t, name=name, state="flying" if k > 20 else "idle", onboard_state="ok", battery_v=4.0 - t * 0.01,
                link_quality=1.0, connected=True, target=p, cross_track_error=0.02 * np.sin(t) if k > 20 else 0.5)), ns(t))
    for eid, (w, status, mm) in {"e1": (1.5, "done", 1), "e2": (2.5, "done", 2), "e3": (-1.0, "failed", 1)}.items():
        rec.write(f"gs/events/{eid}", m.encode(m.EventStatus(t=2.0, id=eid, position=[1.0, 3.0], m=mm, service=1.0,
                                                             arrival=float(eid[1]), status=status, waiting_time=w)), ns(2.0))
    rec.close()


def test_plot_command_writes_the_four_figures(tmp_path, capsys):
    src = tmp_path / "run.mcap"
    synthetic_recording(src)
    run = load_run(src)
    assert sorted(run.tracks) == ["cf1", "cf2"] and len(run.tracks["cf1"].t) == 300
    assert run.arena is not None and run.arena.obstacles == [[[1.8, 1.8], [2.2, 2.2]]]
    ids, w, mm, status = waiting_times(run)
    assert ids == ["e1", "e2", "e3"] and w[:2].tolist() == [1.5, 2.5] and np.isnan(w[2]) and mm.tolist() == [1, 2, 1]
    out = tmp_path / "figs"
    assert main(["plot", str(src), "--out", str(out), "--dpi", "60"]) == 0
    printed = capsys.readouterr().out
    assert "2 drones, 3 events (2 served)" in printed
    for name in ("paths.png", "cross_track_error.png", "waiting_times.png", "battery.png"):
        p = out / name
        assert p.stat().st_size > 5_000, name
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_command_rejects_what_is_not_a_recording(tmp_path, capsys):
    assert main(["plot", str(tmp_path / "missing.mcap")]) == 2
    (tmp_path / "junk.mcap").write_bytes(b"hello")
    assert main(["plot", str(tmp_path / "junk.mcap")]) == 2
    err = capsys.readouterr().err
    assert "no such recording" in err and err.count("\n") == 2  # one line each


def _spawn(args: list[str]) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "groundstation", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)


def test_console_command_is_a_separate_bus_client(station):
    port = free_port()
    proc = _spawn(["console", "--connect", station.endpoint, "--port", str(port), "--duration", "30"])
    try:
        line = proc.stdout.readline()
        assert line.startswith(f"console at http://127.0.0.1:{port}/"), (line, proc.stderr.read() if proc.poll() else "")
        assert b"EMERGENCY STOP ALL" in urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5).read()
        with connect(f"ws://127.0.0.1:{port}/ws", open_timeout=5) as ws:
            t0 = time.monotonic()
            seen = set()
            while "gs.DroneState" not in seen:
                assert time.monotonic() - t0 < 10, seen
                for item in json.loads(ws.recv(timeout=5)):
                    seen.add(item["m"]["type"])
            ws.send(json.dumps({"id": 1, "op": "cmd", "target": "fleet", "command": {"action": "estop"}}))
            while True:
                reply = json.loads(ws.recv(timeout=5))
                if isinstance(reply, dict):
                    break
        assert reply["ok"] and reply["message"] == "all 3 drones stopped"
        assert station.state == ["emergency"] * 3
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert proc.returncode == 0


def test_foxglove_command_export(tmp_path, capsys):
    src = tmp_path / "run.mcap"
    synthetic_recording(src, n_ticks=50)
    assert main(["foxglove", "--export", str(src)]) == 0
    out = tmp_path / "run-foxglove.mcap"
    assert out.stat().st_size > 1000 and "Foxglove messages" in capsys.readouterr().out
    assert main(["foxglove", "--no-foxglove"]) == 2


def test_shipped_foxglove_layout_matches_the_demo_fleet(tmp_path):
    from pathlib import Path

    from groundstation.app.config import load_config
    from groundstation.interop.foxglove_live import layout_json

    root = Path(__file__).resolve().parents[2]
    shipped = (root / "config" / "foxglove-layout.json").read_text()
    names = [d.name for d in load_config(root / "config" / "demo.toml").drones]
    assert json.loads(shipped) == json.loads(layout_json(names))  # regenerate: groundstation foxglove --write-layout
    text = shipped
    for name in names:
        assert f"/drones/{name}/state.cross_track_error" in text and f"/drones/{name}/pose" in text
    for topic in ("/scene/arena", "/scene/regions", "/scene/paths", "/scene/events", "/alerts"):
        assert topic in text


def test_coverage_figure_has_a_colour_bar_a_uav_legend_and_no_machine_path(tmp_path, monkeypatch, capsys):
    from matplotlib.figure import Figure

    shown: list = []
    real = Figure.savefig
    monkeypatch.setattr(Figure, "savefig", lambda self, *a, **k: (shown.append(self), real(self, *a, **k)))
    scenario = tmp_path / "two-uavs.toml"
    scenario.write_text('[arena]\nsize = [4.0, 4.0]\nresolution = 0.2\n[[events]]\nm = 1\nrate = 1.0\n'
                        'density = "uniform"\n[fleet]\nn = 2\nspeed = [1.0, 0.5]\n')
    out = tmp_path / "cov.png"
    rc = main(["coverage", str(scenario), "--plot", str(out)])
    assert rc == 0, capsys.readouterr().err
    assert out.stat().st_size > 10_000
    fig = shown[-1]
    title = fig._suptitle.get_text()
    assert title.startswith("two-uavs ") and str(tmp_path) not in title and "/" not in title.split("[")[0]
    bars = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
    assert len(bars) == 1 and "event density (1/m$^2$)" in bars[0].get_ylabel()
    legend = [t.get_text() for lg in fig.legends for t in lg.get_texts()]
    assert "UAV 0, 1 m/s" in legend and "UAV 1, 0.5 m/s" in legend
    assert all("$" in ax.get_title() for ax in fig.axes[1:] if ax.get_title())  # Z_i^1, Z_i^2 as math text


def test_lissajous_writes_its_plots_by_default_and_none_with_no_plot(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["lissajous", "--size", "0.5", "0.5", "--no-plot"]) == 0
    assert not (tmp_path / "recordings").exists()
    assert main(["lissajous", "--size", "0.5", "0.5"]) == 0
    assert sorted(p.name for p in (tmp_path / "recordings").glob("*.png")) == ["lissajous_1_error.png", "lissajous_1_path.png"]
    assert "wrote recordings/lissajous_1_path.png" in capsys.readouterr().out
