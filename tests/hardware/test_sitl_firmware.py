"""`groundstation sitl`'s simulated Crazyflie through cflib's public API, used as cflib's own
documentation and examples use it: synchronous logging, parameters (a PID gain changing the
flight, persistence), the estimator wait on Kalman variances, the high-level commander (group
masks, broadcast, an uploaded trajectory), the supervisor's arming, the memory table, the
MotionCommander, and a radio-paced link. Real time, loopback only."""
from __future__ import annotations

import contextlib
import math
import socket
import threading
import time

import numpy as np
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.high_level_commander import HighLevelCommander
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.mem import MemoryElement
from cflib.crazyflie.mem.trajectory_memory import CompressedSegment, CompressedStart, Poly4D
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.crazyflie.syncLogger import SyncLogger
from cflib.positioning.motion_commander import MotionCommander
from cflib.utils.reset_estimator import reset_estimator

from drivers.crazyflie import init_cflib
from sim.crtp import planner as pl
from sim.crtp import supervisor as sv
from sim.crtp.sitl import Sitl

pytestmark = pytest.mark.timeout(60)


@pytest.fixture(scope="module")
def toc_cache(tmp_path_factory):
    """One cflib TOC cache for the module: the first connection downloads the tables."""
    return str(tmp_path_factory.mktemp("toc"))


@contextlib.contextmanager
def fleet(toc_cache: str, starts, auto_arming: bool = True, poses: bool = True, kalman: bool = True):
    """A running Sitl, one SyncCrazyflie per drone (estimator set to Kalman as cflib's
    positioning examples do) and a 50 Hz thread sending each drone its mocap pose (extpose)."""
    init_cflib()
    starts = np.asarray(starts, dtype=float)
    sitl = Sitl([f"cf{k + 1}" for k in range(len(starts))], starts, auto_arming=auto_arming, seed=1).start()
    scfs: list[SyncCrazyflie] = []
    stop = threading.Event()
    try:
        for uri in sitl.uris:
            scf = SyncCrazyflie(uri, cf=Crazyflie(rw_cache=toc_cache))
            scf.open_link()
            scfs.append(scf)
            if kalman:
                scf.cf.param.set_value("stabilizer.estimator", "2")

        def feed() -> None:
            while not stop.wait(0.02):
                with sitl.server.lock:
                    p, q = sitl.world.positions, sitl.world.quaternions
                for k, scf in enumerate(scfs):
                    scf.cf.extpos.send_extpose(*p[k], *q[k])

        if poses:
            threading.Thread(target=feed, daemon=True).start()
        yield sitl, scfs
    finally:
        stop.set()
        for scf in scfs:
            scf.close_link()
        sitl.stop()


def _wait(pred, timeout: float, step: float = 0.02) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return bool(pred())


def _pos(sitl: Sitl) -> np.ndarray:
    with sitl.server.lock:
        return sitl.world.positions


def test_sync_logging_of_stabilizer_and_state_estimate(toc_cache):
    with fleet(toc_cache, [[0.7, 0.4, 0.0]]) as (sitl, (scf,)):
        att = LogConfig(name="Stabilizer", period_in_ms=20)
        for n in ("roll", "pitch", "yaw", "thrust"):
            att.add_variable(f"stabilizer.{n}", "float")
        est = LogConfig(name="Estimate", period_in_ms=20)
        for n in ("x", "y", "z"):
            est.add_variable(f"stateEstimate.{n}", "float")
        seen: dict[str, list] = {"Stabilizer": [], "Estimate": []}
        with SyncLogger(scf, [att, est]) as logger:
            for _, data, conf in logger:
                seen[conf.name].append(data)
                if min(len(v) for v in seen.values()) >= 10:
                    break
        e = seen["Estimate"][-1]
        assert math.dist((e["stateEstimate.x"], e["stateEstimate.y"], e["stateEstimate.z"]), (0.7, 0.4, 0.0)) < 0.02
        s = seen["Stabilizer"][-1]
        assert abs(s["stabilizer.roll"]) < 1.0 and abs(s["stabilizer.pitch"]) < 1.0
        assert s["stabilizer.thrust"] == 0.0  # on the floor, motors off


def test_pid_gain_get_set_and_its_effect_in_flight(toc_cache):
    starts = [[0.5, 0.5, 0.0], [1.5, 0.5, 0.0]]
    with fleet(toc_cache, starts) as (sitl, scfs):
        assert float(scfs[1].cf.param.get_value("posCtlPid.zKp")) == pytest.approx(2.0)
        scfs[1].cf.param.set_value("posCtlPid.zKp", 0.5)  # the cached value follows the drone's answer
        assert _wait(lambda: float(scfs[1].cf.param.get_value("posCtlPid.zKp")) == pytest.approx(0.5), 2.0)
        for scf in scfs:
            scf.cf.high_level_commander.takeoff(0.5, 1.5)
        z = []
        t0 = time.monotonic()
        while time.monotonic() - t0 < 2.5:
            z.append(_pos(sitl)[:, 2])
            time.sleep(0.02)
        z = np.array(z)
        # the soft z gain lags its take-off reference: at the end it is still well below
        assert abs(z[-1, 0] - 0.5) < 0.05
        assert z[-1, 1] < z[-1, 0] - 0.03 and np.abs(z[:, 1] - 0.5).mean() > 1.3 * np.abs(z[:, 0] - 0.5).mean()


def test_persistent_parameter_store_read_back_and_clear(toc_cache):
    with fleet(toc_cache, [[0.5, 0.5, 0.0]], poses=False, kalman=False) as (sitl, (scf,)):
        cf = scf.cf
        name = "pid_attitude.roll_kp"
        assert cf.param.toc.get_element_by_complete_name(name).is_persistent()
        assert not cf.param.toc.get_element_by_complete_name("stabilizer.controller").is_persistent()
        got: dict[str, object] = {}
        done = threading.Event()

        def state_cb(n, state):
            got["state"] = state
            done.set()

        def stored_cb(n, ok):
            got["stored"] = ok
            done.set()

        cf.param.set_value(name, 7.5)
        cf.param.persistent_store(name, stored_cb)
        assert done.wait(2.0) and got["stored"] is True
        done.clear()
        cf.param.persistent_get_state(name, state_cb)
        assert done.wait(2.0)
        st = got["state"]
        assert st.is_stored and st.default_value == pytest.approx(6.0) and st.stored_value == pytest.approx(7.5)
        done.clear()
        cf.param.persistent_clear(name, stored_cb)
        assert done.wait(2.0) and got["stored"] is True
        done.clear()
        cf.param.persistent_get_state(name, state_cb)
        assert done.wait(2.0) and not got["state"].is_stored
        # the misc channel's set-by-name (cflib set_value_raw, Crazyswarm2's path) takes effect
        cf.param.set_value_raw("pid_rate.roll_kd", 0x06, 3.25)
        assert _wait(lambda: abs(sitl.server.firmware[0].param("pid_rate.roll_kd") - 3.25) < 1e-6, 2.0)


def test_high_level_takeoff_go_to_land_two_drones_group_mask_broadcast(toc_cache, capture):
    starts = [[0.5, 0.5, 0.0], [1.5, 0.5, 0.0]]
    with fleet(toc_cache, starts) as (sitl, scfs):
        for k, scf in enumerate(scfs):
            scf.cf.param.set_value("hlCommander.groupmask", 1 << k)  # cf1 in group 1, cf2 in group 2
        # group commands go once to the radio's broadcast address, built by cflib's own commander
        cap = capture(12)
        hl = HighLevelCommander(cap)
        bsock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        port = int(sitl.broadcast_uri.rsplit(":", 1)[1])

        def broadcast(fn, *args, **kw):
            cap.packets.clear()
            fn(*args, **kw)
            for pk in cap.packets:
                bsock.sendto(pk, ("127.0.0.1", port))

        broadcast(hl.takeoff, 0.5, 2.0)  # all groups
        time.sleep(2.5)
        p = _pos(sitl)
        assert np.allclose(p[:, 2], 0.5, atol=0.05), p
        broadcast(hl.go_to, 0.0, 0.5, 0.0, 0.0, 2.0, relative=True, group_mask=1)  # cf1 only
        scfs[1].cf.high_level_commander.go_to(1.5, 0.5, 0.8, 0.0, 2.0)  # cf2 on its own link, absolute
        time.sleep(2.8)
        p = _pos(sitl)
        # within 3 cm across, the PID's slow z integral leaves up to ~5 cm above after a climb
        assert np.linalg.norm(p[0, :2] - [0.5, 1.0]) < 0.03 and abs(p[0, 2] - 0.5) < 0.06, p
        assert np.linalg.norm(p[1, :2] - [1.5, 0.5]) < 0.03 and abs(p[1, 2] - 0.8) < 0.07, p
        bits = scfs[0].cf.supervisor.read_bitfield()
        assert bits & sv.IS_FLYING and bits & sv.HL_ACTIVE and bits & sv.HL_FINISHED
        broadcast(hl.land, 0.0, 2.0)
        assert _wait(lambda: bool(np.all(_pos(sitl)[:, 2] < 0.02)), 4.0)
        time.sleep(0.3)
        with sitl.server.lock:
            assert not sitl.world.crashed.any()
            assert np.abs(sitl.world.motor_pwm).max() == 0.0  # a finished landing stops the motors


def test_uploaded_trajectory_is_flown_within_5_cm(toc_cache):
    T = 2.5
    with fleet(toc_cache, [[1.0, 1.0, 0.0]]) as (sitl, (scf,)):
        cf = scf.cf
        reset_estimator(cf)  # cflib's own wait: Kalman variances settle once poses arrive
        assert sitl.server.firmware[0].var.max() < 1e-3
        # two pieces, relative to the start: a smooth 0.3 m step in x and 0.2 m in y, and back
        s3, s2 = -2.0 / T ** 3, 3.0 / T ** 2
        out = Poly4D(T, Poly4D.Poly([0, 0, 0.3 * s2, 0.3 * s3, 0, 0, 0, 0]),
                     Poly4D.Poly([0, 0, 0.2 * s2, 0.2 * s3, 0, 0, 0, 0]), Poly4D.Poly([0.0] * 8), Poly4D.Poly([0.0] * 8))
        back = Poly4D(T, Poly4D.Poly([0.3, 0, -0.3 * s2, -0.3 * s3, 0, 0, 0, 0]),
                      Poly4D.Poly([0.2, 0, -0.2 * s2, -0.2 * s3, 0, 0, 0, 0]), Poly4D.Poly([0.0] * 8),
                      Poly4D.Poly([0.0] * 8))
        (mem,) = cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
        mem.trajectory = [out, back]
        assert mem.write_data_sync()
        hl = cf.high_level_commander
        hl.define_trajectory(3, 0, 2)
        hl.takeoff(0.6, 2.0)
        time.sleep(2.5)
        hl.start_trajectory(3, 1.0, relative_position=True)
        start = _pos(sitl)[0].copy()
        path = []
        t0 = time.monotonic()
        while time.monotonic() - t0 < 2 * T + 1.0:
            path.append(_pos(sitl)[0])
            time.sleep(0.02)
        s = np.linspace(0.0, 1.0, 200)[:, None]
        ref = start + np.hstack([0.3 * (3 * s ** 2 - 2 * s ** 3), 0.2 * (3 * s ** 2 - 2 * s ** 3), 0 * s])
        dist = np.min(np.linalg.norm(np.array(path)[:, None, :] - ref[None], axis=2), axis=1)
        assert dist.max() < 0.05, dist.max()
        assert max(p[0] for p in path) - start[0] > 0.27  # it really went out
        assert np.linalg.norm(path[-1] - start) < 0.05  # and came back
        hl.land(0.0, 2.0)
        assert _wait(lambda: _pos(sitl)[0, 2] < 0.02, 4.0)


def test_supervisor_requires_arming_where_the_platform_does(toc_cache):
    with fleet(toc_cache, [[0.5, 0.5, 0.0]], auto_arming=False) as (sitl, (scf,)):
        sup = scf.cf.supervisor
        assert sup.can_be_armed and not sup.is_armed and not sup.is_auto_armed and not sup.can_fly
        scf.cf.high_level_commander.takeoff(0.5, 1.0)
        time.sleep(1.2)
        assert _pos(sitl)[0, 2] < 0.01  # not armed: the supervisor keeps the motors off
        sup.send_arming_request(True)
        assert _wait(lambda: sup.is_armed and sup.can_fly, 2.0)
        scf.cf.high_level_commander.takeoff(0.5, 1.0)
        assert _wait(lambda: _pos(sitl)[0, 2] > 0.45, 3.0)
        assert _wait(lambda: sup.is_flying, 1.0)


def test_memory_table_eeprom_config_block_and_deck_memory(toc_cache):
    with fleet(toc_cache, [[0.5, 0.5, 0.0]], poses=False, kalman=False) as (sitl, (scf,)):
        mem = scf.cf.mem
        kinds = sorted(m.type for m in mem.mems)
        assert kinds == [MemoryElement.TYPE_I2C, MemoryElement.TYPE_TRAJ, MemoryElement.TYPE_DECK_MEMORY]
        (eeprom,) = mem.get_mems(MemoryElement.TYPE_I2C)
        done = threading.Event()
        eeprom.update(lambda m: done.set())
        assert done.wait(2.0) and eeprom.valid
        assert eeprom.elements["radio_channel"] == 80 and eeprom.elements["radio_address"] == 0xE7E7E7E701
        eeprom.elements["pitch_trim"] = 1.5
        done.clear()
        eeprom.write_data(lambda m, addr: done.set())
        assert done.wait(2.0)
        done.clear()
        eeprom.update(lambda m: done.set())
        assert done.wait(2.0) and eeprom.valid and eeprom.elements["pitch_trim"] == pytest.approx(1.5)
        (decks,) = mem.get_mems(MemoryElement.TYPE_DECK_MEMORY)
        found: dict = {}
        done.clear()
        decks.query_decks(lambda d: (found.update(d), done.set()))
        assert done.wait(2.0) and found == {}  # a deckless Crazyflie


def test_motion_commander_take_off_and_landing_is_no_crash(toc_cache):
    with fleet(toc_cache, [[0.5, 0.5, 0.0]]) as (sitl, (scf,)):
        with MotionCommander(scf, default_height=0.3) as mc:
            time.sleep(1.0)
            assert abs(_pos(sitl)[0, 2] - 0.3) < 0.06
            mc.forward(0.3, velocity=0.3)
        time.sleep(0.5)
        p = _pos(sitl)[0]
        assert p[2] < 0.02 and abs(p[0] - 0.8) < 0.08
        bits = scf.cf.supervisor.read_bitfield()
        assert not bits & (sv.IS_CRASHED | sv.IS_TUMBLED | sv.IS_LOCKED)
        with sitl.server.lock:
            assert not sitl.world.crashed[0]


def test_link_is_paced_like_a_radio_and_loses_no_echo():
    """500 echoes sent at once (cflib's link bandwidth check): every one answered, at the
    link's rate, none lost in the client's socket buffer."""
    sitl = Sitl(["cf1"], np.array([[0.5, 0.5, 0.0]]), seed=1).start()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.connect(("127.0.0.1", int(sitl.uris[0].rsplit(":", 1)[1])))
        s.settimeout(1.0)
        t0 = time.monotonic()
        for k in range(500):
            s.send(bytes((0xFC, k & 0xFF, k >> 8)) + bytes(27))  # link port, echo channel
        got = []
        with contextlib.suppress(socket.timeout):
            while len(got) < 500:
                got.append(s.recv(64))
        elapsed = time.monotonic() - t0
        assert len(got) == 500
        assert [g[1] | g[2] << 8 for g in got] == list(range(500))
        assert elapsed > 0.4  # about 1000 exchanges/s, not one burst
    finally:
        s.close()
        sitl.stop()


def test_compressed_trajectory_decodes_as_the_bezier_cflib_packed():
    start = CompressedStart(0.5, -0.25, 1.0, 0.0)
    seg1 = CompressedSegment(2.0, [0.9], [0.1, 0.3, 0.5], [], [math.radians(30)])
    seg2 = CompressedSegment(1.0, [0.9, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2], [], [1.5], [])
    blob = bytes(start.pack() + seg1.pack() + seg2.pack()) + bytes(3)
    pieces = pl.decode_compressed(blob + bytes(64), 0)
    assert [d for _, d in pieces] == [2.0, 1.0]
    traj = pl.Piecewise(pieces)
    g0, _ = traj.eval(0.0)
    g1, _ = traj.eval(2.0)
    g2, ended = traj.eval(3.5)
    assert np.allclose(g0.pos, [0.5, -0.25, 1.0]) and g0.yaw == pytest.approx(0.0)
    assert np.allclose(g1.pos, [0.9, 0.5, 1.0], atol=1e-9) and g1.yaw == pytest.approx(math.radians(30), abs=3e-3)
    assert ended and np.allclose(g2.pos, [0.2, 0.5, 1.5], atol=1e-9) and np.allclose(g2.vel, 0.0)
    # a cubic Bezier's start tangent: 3 (P1 - P0) / T
    assert traj.eval(0.0)[0].vel[1] == pytest.approx(3 * (0.1 + 0.25) / 2.0, rel=1e-6)


def test_planner_go_to_is_a_rest_to_rest_7th_order_polynomial_and_lands_to_a_stop():
    plan = pl.Planner()
    assert plan.takeoff([0, 0, 0], 0.0, 1.0, 0.0, 2.0, 10.0) == 0
    g, _ = plan.traj.eval(11.0)
    assert g.pos[2] == pytest.approx(0.5) and g.vel[2] > 0  # symmetric profile: halfway at half time
    assert plan.current_goal(12.5).pos[2] == pytest.approx(1.0) and plan.state == pl.FLYING
    assert plan.go_to(None, True, [1.0, 0.0, 0.0], math.pi / 2, 2.0, 13.0) == 0
    end = plan.current_goal(15.0)
    assert np.allclose(end.pos, [1.0, 0.0, 1.0]) and np.allclose(end.vel, 0.0) and end.yaw == pytest.approx(math.pi / 2)
    assert plan.takeoff([0, 0, 0], 0.0, 1.0, 0.0, 2.0, 15.0) == 1  # already flying
    assert plan.land([1, 0, 1], 0.0, 0.0, 0.0, 2.0, 15.0) == 0
    assert plan.current_goal(16.0) is not None and plan.current_goal(17.1) is None and plan.stopped
