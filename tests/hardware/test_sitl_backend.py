"""config/sitl.toml's path: mocap kind "sim" starts the CRTP sims in-process, the cflib
fleet connects to them, and mocap poses reach every estimator packed through the
simulated radio's broadcast port."""
from __future__ import annotations

import time
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from drivers.radio import RadioConfig
from groundstation.app.backend import make_crazyflie_fleet, make_pose_source
from groundstation.app.config import DroneSection, MocapSection
from groundstation.core import schema
from sim.config import SimConfig
from sim.crtp import free_udp_ports

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.timeout(90)


def _sitl_config(tmp_path):
    raw = tomllib.loads((ROOT / "config" / "sitl.toml").read_text())
    ports = free_udp_ports(len(raw["drone"]) + 1)
    for d, port in zip(raw["drone"], ports):
        d["uri"] = f"udp://127.0.0.1:{port}"
    raw["radio"]["sim_broadcast"] = f"udp://127.0.0.1:{ports[-1]}"
    raw["radio"]["toc_cache"] = str(tmp_path / "toc")
    return SimpleNamespace(
        drones=[schema.load(DroneSection, d, "sitl.toml", f"drone[{k}]") for k, d in enumerate(raw["drone"])],
        mocap=schema.load(MocapSection, raw["mocap"], "sitl.toml", "mocap"),
        sim=schema.load(SimConfig, raw["sim"], "sitl.toml", "sim"),
        radio=schema.load(RadioConfig, raw["radio"], "sitl.toml", "radio"))


def test_sitl_config_flies_the_cflib_fleet_on_packed_poses(tmp_path):
    cfg = _sitl_config(tmp_path)
    poses = make_pose_source(cfg)
    drivers = {}
    try:
        drivers = make_crazyflie_fleet(cfg, "sitl.toml", poses=poses)
        assert sorted(drivers) == ["cf1", "cf2", "cf3", "cf4"]
        assert all(d.pose_sink is not None for d in drivers.values())  # packed via broadcast
        for d in drivers.values():
            d.connect(5.0)
        deadline = time.monotonic() + 5.0
        while not all(d.estimator_converged() for d in drivers.values()) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert all(d.estimator_converged() for d in drivers.values())
        time.sleep(1.0)
        server = poses.sitl.server
        before = server.counts()[:, 1].copy()
        time.sleep(1.0)
        pose_rate = server.counts()[:, 1] - before
        assert np.all(pose_rate > 50), pose_rate  # ~100 poses/s each from ~50 packed packets/s (rate: see the benchmark)
        sink = drivers["cf1"].pose_sink
        assert sink is drivers["cf4"].pose_sink  # one broadcaster for the simulated radio
        lat = poses.latest()
        assert set(lat) == {"cf1", "cf2", "cf3", "cf4"}
        assert abs(lat["cf1"].t - time.monotonic()) < 0.2  # wall-clock time stamps for the station
        for d, k in zip(drivers.values(), range(4)):
            assert np.linalg.norm(d.estimate()["position"] - cfg.drones[k].start) < 0.02
    finally:
        for d in drivers.values():
            d.disconnect()
        poses.close()
