"""CrazyflieDriver pieces: onboard-state decoding, the non-blocking sender, thrust unlock
order, connect failure, and the pre-flight checklist over real CRTP telemetry."""
from __future__ import annotations

import time

import numpy as np
import pytest

from drivers.base import DriverError, Pose, Telemetry
from drivers.crazyflie import CrazyflieDriver, onboard_state, preflight_problems
from drivers.radio import RadioConfig
from sim.crtp import CrtpServer, free_udp_ports

pytestmark = pytest.mark.timeout(60)


def test_onboard_state_from_supervisor_bits():
    can_fly, flying, locked, crashed = 1 << 3, 1 << 4, 1 << 6, 1 << 7
    assert onboard_state(can_fly, 0.01, False) == "ready"
    assert onboard_state(can_fly | flying, 0.01, True) == "flying"
    assert onboard_state(can_fly | flying, 0.7, True) == "watchdog_level"  # no setpoint for > 0.5 s
    assert onboard_state(locked, 2.5, True) == "watchdog_cut"
    assert onboard_state(locked, 2.5, True, stopped=True) == "locked"  # we stopped it ourselves
    assert onboard_state(locked | crashed, 0.0, True) == "crashed"
    assert onboard_state(0, 0.0, False) == "locked"


class FakeCf:
    """cflib.Crazyflie as the sender thread sees it: link, commander and extpos calls."""

    def __init__(self):
        self.link = object()
        self.calls = []
        self.commander = self
        self.extpos = self

    def __getattr__(self, name):
        if name.startswith("send_"):
            return lambda *a: self.calls.append((name, a))
        raise AttributeError(name)


def test_sender_never_blocks_keeps_newest_and_never_drops_urgent():
    d = CrazyflieDriver("x", "udp://127.0.0.1:1", RadioConfig(setpoint_hz=50.0, pose_hz=50.0))
    fake = FakeCf()
    d._sender.cf = fake
    t0 = time.perf_counter()
    for k in range(200):  # 200 calls as fast as possible
        d.send_attitude(0.0, 0.1, 0.0, 0.3)
        d.send_external_pose(Pose(0.0, np.array([k, 0.0, 0.0])))
    call_s = (time.perf_counter() - t0) / 400
    time.sleep(0.15)
    d.stop()
    time.sleep(0.05)
    d._sender.close()
    names = [c[0] for c in fake.calls]
    assert call_s < 2e-4  # the caller never waits for the link
    assert names[0] == "send_setpoint" and fake.calls[0][1] == (0.0, 0.0, 0.0, 0)  # thrust unlock first
    assert names[1] == "send_setpoint" and fake.calls[1][1][1] == pytest.approx(5.729578, abs=1e-5)
    sp = [c for c in fake.calls if c[0] == "send_setpoint"]
    assert 2 <= len(sp) <= 1 + 0.2 * 50 + 2  # at most setpoint_hz: the newest wins
    poses = [c for c in fake.calls if c[0] == "send_extpose"]
    assert poses[-1][1][0] == 199  # newest pose delivered
    assert names[-1] == "send_stop_setpoint"  # stop is queued, never dropped, nothing after it


def test_connect_to_nothing_fails_fast_with_the_reason():
    port = free_udp_ports(1)[0]
    d = CrazyflieDriver("ghost", f"udp://127.0.0.1:{port}", RadioConfig(toc_cache=""))
    t0 = time.monotonic()
    with pytest.raises(DriverError, match=f"ghost: cannot connect to udp://127.0.0.1:{port}"):
        d.connect(timeout=1.0)
    assert time.monotonic() - t0 < 2.0
    d._sender.close()


def test_preflight_refuses_low_battery_and_missing_body(spy_world, tmp_path):
    world = spy_world(3)
    world.battery_v[:] = [4.10, 3.55, 4.05]
    server = CrtpServer(world, free_udp_ports(3)).start()
    drivers = [CrazyflieDriver(f"cf{k + 1}", uri, RadioConfig(toc_cache=str(tmp_path))) for k, uri in enumerate(server.uris)]
    try:
        for d in drivers:
            d.connect(20.0)
        for _ in range(40):  # mocap poses stream to cf1 and cf2 only
            for d in drivers[:2]:
                d.send_external_pose(Pose(time.monotonic(), np.zeros(3)))
            time.sleep(0.01)
        now = time.monotonic()
        poses = {"cf1": Pose(now, np.zeros(3)), "cf2": Pose(now, np.zeros(3))}  # cf3's body missing
        tel = {d.name: d.telemetry() for d in drivers}
        conv = {d.name: d.estimator_converged() for d in drivers}
        problems = preflight_problems(tel, poses, {"cf3": "cf3"}, conv, now, min_link_quality=0.5)
        assert any(p.startswith("cf2: battery 3.55 V < 3.80 V") for p in problems), problems
        assert "cf3: mocap body 'cf3' not tracked" in problems
        assert any(p.startswith("cf3: estimator not converged") for p in problems)
        assert not [p for p in problems if p.startswith("cf1")], problems  # cf1 is clear to fly
        stale = preflight_problems(tel, {"cf1": Pose(now - 1.0, np.zeros(3))}, {}, conv, now)
        assert "cf1: mocap body 'cf1' last seen 1.00 s ago" in stale
        down = preflight_problems({"cf1": Telemetry(0, 4.2, 0.0, "ready", connected=False)}, poses, {}, conv, now)
        assert down == ["cf1: no radio link"]
    finally:
        for d in drivers:
            d.disconnect()
        server.stop()


def test_silent_link_reported_lost_then_reconnected(spy_world, tmp_path):
    """The radio goes quiet (the world's link fault): lost after ~link_timeout, and the
    driver reconnects by itself once the drone answers again."""
    world = spy_world(1)
    up = [True]
    world.link_up = lambda i: up[0]
    server = CrtpServer(world, free_udp_ports(1)).start()
    d = CrazyflieDriver("cf1", server.uris[0], RadioConfig(toc_cache=str(tmp_path), reconnect_interval=0.2))
    try:
        d.connect(timeout=20.0)
        time.sleep(0.2)
        assert d.telemetry().connected and d.connects == 1
        up[0] = False
        t0 = time.monotonic()
        while d.telemetry().connected and time.monotonic() - t0 < 3.0:
            time.sleep(0.01)
        lost_after = time.monotonic() - t0
        assert 0.4 < lost_after < 1.0, lost_after
        assert "no log data" in d.lost_reason
        time.sleep(0.5)
        up[0] = True
        t1 = time.monotonic()
        while not d.telemetry().connected and time.monotonic() - t1 < 5.0:
            time.sleep(0.02)
        assert d.telemetry().connected and d.connects == 2, time.monotonic() - t1
    finally:
        d.disconnect()
        server.stop()
