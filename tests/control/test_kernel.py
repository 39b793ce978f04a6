"""The compiled tick equals the numpy laws composed step by step (reference_step)."""
import copy
import dataclasses
import zlib

import numpy as np
import pytest

from groundstation.control.config import ControlConfig, DroneGains
from groundstation.control.controller import FleetController
from groundstation.control.estimator import Estimate
from groundstation.control.paths import lissajous_points, straight_path
from tests.control.reference_step import reference_step


def _fleet(cfg, n, rng):
    ctl = FleetController(n, cfg, [DroneGains(vel_kp_xy=float(rng.uniform(3, 8))) for _ in range(n)])
    centre = np.array([2.0, 2.0, 1.0])
    for i in range(n):
        r = i % 4
        if r == 0:
            ctl.set_hold(i, centre + rng.normal(0, 0.3, 3), float(rng.uniform(-3, 3)))
        elif r == 1:
            ctl.set_path(i, lissajous_points(60, 1.0, 1.0, tuple(centre)))
        elif r == 2:
            p = straight_path(centre + rng.normal(0, 0.5, 3), centre + rng.normal(0, 0.5, 3), 0.4, 0.07)
            ctl.set_path(i, p.waypoints, p.speeds)
        # r == 3 stays idle
    return ctl


@pytest.mark.parametrize("mode", ["velocity", "position", "onboard"])
@pytest.mark.parametrize("method", ["cross_track", "radius", "curvature_lengthened"])
def test_kernel_equals_numpy_laws(mode, method):
    rng = np.random.default_rng(zlib.crc32(f"{mode}-{method}".encode()))  # hash() is salted per process
    cfg = dataclasses.replace(ControlConfig(), mode=mode, path_method=method, max_speed=0.6)
    n = 16
    a = _fleet(cfg, n, rng)
    b = copy.deepcopy(a)
    pos = np.array([2.0, 2.0, 1.0]) + rng.normal(0, 0.4, (n, 3))
    pos[3::8, 2] = 0.05  # some idle drones lie on the floor: no obstacles
    vel = rng.normal(0, 0.3, (n, 3))
    yaw = rng.uniform(-3, 3, n)
    active = rng.random(n) < 0.9
    avoided = 0
    for k in range(60):
        pos = pos + 0.01 * vel
        vel = vel + rng.normal(0, 0.05, (n, 3))
        valid = rng.random(n) < 0.95
        p = pos.copy()
        if k == 30:
            p[0] = np.nan
        ages = np.where(np.arange(n) % 5 == 4, 0.05 * k, 0.0)  # some estimates coast: wider avoidance
        est = Estimate(0.01 * k, p, vel.copy(), yaw.copy(), valid, ages)
        ca = a.step(0.01, est, active)
        cb = reference_step(b, 0.01, est, active)
        for f in ("roll", "pitch", "yaw_rate", "thrust", "velocity_setpoint", "position_setpoint",
                  "cross_track_error", "avoiding"):
            assert getattr(ca, f) == pytest.approx(getattr(cb, f), abs=1e-9), (k, f)
        avoided += int(ca.avoiding.sum())
        assert np.array_equal(a.idx, b.idx) and np.array_equal(a.kind, b.kind)
        assert a.i_pos == pytest.approx(b.i_pos, abs=1e-12) and a.i_vel == pytest.approx(b.i_vel, abs=1e-12)
    assert avoided > 0  # the avoidance branch was exercised
