"""Unmodified cflib, through CrazyflieDriver, flies two simulated Crazyflies on CRTP/UDP links.

Real time (the CRTP sims run on the wall clock), onboard position mode: the test streams
the sim's mocap poses as extpose and position setpoints at 100 Hz, as the station does.
"""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from drivers.base import Pose
from drivers.crazyflie import CrazyflieDriver
from drivers.radio import RadioConfig
from sim.config import SimConfig
from sim.crtp import CrtpServer, free_udp_ports
from sim.world import SimWorld

pytestmark = pytest.mark.timeout(90)
STARTS = np.array([[0.5, 0.5, 0.0], [1.5, 0.5, 0.0]])


@pytest.fixture
def fleet(tmp_path):
    world = SimWorld(["cf1", "cf2"], STARTS, SimConfig(seed=3))
    world.advance(world.dt)  # compile the kernel before the links start
    server = CrtpServer(world, free_udp_ports(2)).start()
    cfg = RadioConfig(toc_cache=str(tmp_path / "toc"))
    drivers = [CrazyflieDriver(f"cf{k + 1}", uri, cfg) for k, uri in enumerate(server.uris)]
    stop = threading.Event()

    def mocap() -> None:  # the sim's mocap (truth) -> extpose, 100 Hz
        while not stop.wait(0.01):
            with server.lock:
                p, q = world.positions, world.quaternions
            for k, d in enumerate(drivers):
                d.send_external_pose(Pose(time.monotonic(), p[k], q[k]))

    feeder = threading.Thread(target=mocap, daemon=True)
    yield world, server, drivers, feeder
    stop.set()
    for d in drivers:
        d.disconnect()
    server.stop()


def _fly(world, server, drivers, targets, seconds, z_from=None):
    """Stream position setpoints (ramping z from z_from) for `seconds`; per-drone error trace."""
    t0, errs = time.monotonic(), []
    while (el := time.monotonic() - t0) < seconds:
        tgt = targets.copy()
        if z_from is not None:
            tgt[:, 2] = z_from + (targets[:, 2] - z_from) * min(1.0, el / (0.8 * seconds))
        for k, d in enumerate(drivers):
            if d.telemetry().connected:
                d.send_position(tgt[k], 0.0)
        with server.lock:
            errs.append(np.linalg.norm(world.positions - tgt, axis=1))
        time.sleep(0.01)
    return np.array(errs)


def test_connect_params_logs_takeoff_hover_land_and_link_loss(fleet):
    world, server, drivers, feeder = fleet
    for d in drivers:
        d.connect(timeout=20.0)
        assert d.connect_time < 10.0  # uncached: the real firmware tables (~1000 entries) are downloaded
    # parameters the mode needs, as the simulated firmware holds them
    for fw in server.firmware:
        assert fw.param("stabilizer.estimator") == 2 and fw.param("stabilizer.controller") == 1
        assert fw.param("kalman.resetEstimation") == 0
    # log data arrives: battery, link quality, state
    time.sleep(0.3)
    for k, d in enumerate(drivers):
        tel = d.telemetry()
        assert tel.connected and tel.link_quality > 0.8
        assert abs(tel.battery_v - world.battery_v[k]) < 0.05
        assert not d.estimator_converged()  # reset: 100 m std until poses arrive
    feeder.start()
    deadline = time.monotonic() + 2.0
    while not all(d.estimator_converged() for d in drivers) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert all(d.estimator_converged() for d in drivers)

    hover = STARTS + [0.0, 0.0, 0.5]
    _fly(world, server, drivers, hover, 2.5, z_from=0.0)  # take off
    _fly(world, server, drivers, hover, 1.0)  # settle
    errs = _fly(world, server, drivers, hover, 5.0)  # hover 5 s
    assert errs.shape[0] > 300  # the loop really ran ~100 Hz
    assert errs.max() < 0.05, f"hover error {errs.max(axis=0)} m"
    assert all(d.telemetry().onboard_state == "flying" for d in drivers)
    est = drivers[0].estimate()["position"]
    assert np.linalg.norm(est - hover[0]) < 0.05  # the logged onboard estimate agrees

    # kill cf2's link mid-flight: reported lost within 1 s, cf1 lands safely
    t_kill = time.monotonic()
    server.kill(1)
    lost_after = None
    landing = hover.copy()
    landing[:, 2] = 0.0
    t0 = time.monotonic()
    while time.monotonic() - t0 < 3.0:
        drivers[0].send_position(np.array([*hover[0, :2], 0.5 - 0.5 * min(1.0, (time.monotonic() - t0) / 2.5)]), 0.0)
        if lost_after is None and not drivers[1].telemetry().connected:
            lost_after = time.monotonic() - t_kill
        time.sleep(0.01)
    assert lost_after is not None and lost_after < 1.0, lost_after
    drivers[0].stop()
    time.sleep(0.3)
    assert world.positions[0, 2] < 0.03 and not world.crashed[0]
    assert np.linalg.norm(world.positions[0, :2] - STARTS[0, :2]) < 0.05
    assert drivers[0].telemetry().onboard_state == "locked" and drivers[0].telemetry().connected
    # the lost drone's own firmware watchdog took over (levelling, then motors cut after 2 s)
    assert world.onboard_state(1) in ("watchdog_level", "watchdog_cut", "crashed")
