"""The simulated firmware decodes exactly what unmodified cflib encodes."""
from __future__ import annotations

import struct

import numpy as np
import pytest
from cflib.crazyflie.commander import Commander
from cflib.crazyflie.localization import Localization
from cflib.utils.encoding import compress_quaternion, decompress_quaternion

from drivers.radio import compress_quaternions, pack_poses
from sim.crtp import protocol as p
from sim.crtp.firmware import SimFirmware


def _feed(fw, packets):
    return [fw.handle(pk, 0.0) for pk in packets]


def test_commander_packets_reach_the_world_in_cflib_argument_units(spy_world, capture):
    cap = capture(10)
    cmd = Commander(cap)
    cmd.send_setpoint(5.0, -7.5, 30.0, 42000)
    cmd.send_velocity_world_setpoint(0.25, -0.5, 0.125, 45.0)
    cmd.send_hover_setpoint(0.5, 0.25, -20.0, 0.75)
    cmd.send_position_setpoint(1.5, -2.0, 0.5, 90.0)
    cmd.send_notify_setpoint_stop()
    cmd.send_stop_setpoint()
    world = spy_world(1)
    fw = SimFirmware(world, 0)
    assert all(r == [] for r in _feed(fw, cap.packets))
    assert world.calls[0] == ("send_setpoint", 0, 5.0, -7.5, 30.0, 42000)  # cflib put -pitch on the wire
    assert world.calls[1] == ("send_velocity_world_setpoint", 0, 0.25, -0.5, 0.125, 45.0)
    assert world.calls[2] == ("send_hover_setpoint", 0, 0.5, 0.25, -20.0, 0.75)
    assert world.calls[3] == ("send_position_setpoint", 0, 1.5, -2.0, 0.5, 90.0)
    assert world.calls[4] == ("send_notify_setpoint_stop", 0)
    assert world.calls[5] == ("send_stop_setpoint", 0)
    assert fw.counters.setpoint == 5  # the meta command is not a setpoint


def test_legacy_generic_types_undo_cflibs_yaw_sign_flip(spy_world, capture):
    cap = capture(8)  # old firmware: cflib sends TYPE_*_LEGACY with -yawrate
    with pytest.warns(DeprecationWarning):
        Commander(cap).send_velocity_world_setpoint(0.1, 0.2, 0.3, 40.0)
    world = spy_world(1)
    _feed(SimFirmware(world, 0), cap.packets)
    assert cap.packets[0][1] == p.TYPE_VELOCITY_WORLD_LEGACY
    assert world.calls[0][-1] == pytest.approx(40.0)


def test_extpose_and_extpos_reach_the_estimator(spy_world, capture):
    cap = capture()
    loc = Localization(_WithPort(cap))
    loc.send_extpose([1.0, 2.0, 0.5], [0.0, 0.0, 0.38268343, 0.92387953])
    loc.send_extpos([0.5, -0.5, 1.0])
    world = spy_world(1)
    fw = SimFirmware(world, 0)
    fw.set_param("stabilizer.estimator", 2)  # only the Kalman filter takes external poses
    _feed(fw, cap.packets)
    name, i, *v = world.calls[0]
    assert name == "send_extpose" and np.allclose(v, [1, 2, 0.5, 0, 0, 0.38268343, 0.92387953], atol=1e-6)
    name, i, *v = world.calls[1]  # position only: keeps the last orientation
    assert np.allclose(v, [0.5, -0.5, 1.0, 0, 0, 0.38268343, 0.92387953], atol=1e-6)
    assert fw.counters.pose == 2
    # two poses with std 0.01 m shrink the 100 m initial std to ~7 mm
    assert fw.var[0] < 1e-4 and fw.var[2] < 1e-4


class _WithPort:
    """Localization registers a port callback on construction; nothing else is used."""

    def __init__(self, cap):
        self._cap = cap

    def add_port_callback(self, port, cb):
        pass

    def send_packet(self, pk, *a, **k):
        self._cap.send_packet(pk)

    @property
    def platform(self):
        return self._cap


def test_quaternion_compression_matches_cflib_bit_for_bit():
    rng = np.random.default_rng(7)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    ours = compress_quaternions(q)
    assert [int(c) for c in ours] == [compress_quaternion(x) for x in q]
    back = p.decompress_quaternions(ours)
    ref = np.array([decompress_quaternion(int(c)) for c in ours])
    assert np.abs(back - ref).max() < 1e-12
    # 9-bit "smallest three": the rotation angle error stays below 0.5 degree
    dot = np.abs(np.sum(back * q, axis=1))
    assert np.degrees(2 * np.arccos(np.minimum(dot, 1.0))).max() < 0.5


def test_ext_pose_packed_decoded_by_each_drone_for_itself_only(spy_world):
    rng = np.random.default_rng(3)
    n = 5
    ids = np.array([0x01, 0x02, 0x03, 0xE7, 0x10])
    pos = rng.uniform(-3, 3, size=(n, 3))
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    payloads = pack_poses(ids, pos, q)
    assert len(payloads) == 3 and [len(x) for x in payloads] == [23, 23, 12]  # 1 + 2 x 11 bytes
    # the firmware's own decoder view of every packet
    dec_ids, dec_pos, dec_q = zip(*(p.decode_pose_packed(x) for x in payloads))
    assert np.array_equal(np.concatenate(dec_ids), ids)
    assert np.abs(np.concatenate(dec_pos) - pos).max() <= 0.0005 + 1e-12  # mm rounding
    dots = np.abs(np.sum(np.concatenate(dec_q) * q, axis=1))
    assert dots.min() > 0.9999
    world = spy_world(n)
    fws = [SimFirmware(world, k, int(ids[k])) for k in range(n)]
    for fw in fws:
        fw.set_param("stabilizer.estimator", 2)
        for x in payloads:
            fw.handle(p.packet(p.PORT_LOCALIZATION, p.LOC_GENERIC_CH, x), 0.0)
    got = {c[1]: c[2:] for c in world.calls}
    assert sorted(got) == list(range(n)) and len(world.calls) == n  # each drone took exactly its own item
    for k in range(n):
        assert np.allclose(got[k][:3], pos[k], atol=0.0005 + 1e-9)


def test_toc_item_and_param_roundtrip_format(spy_world):
    fw = SimFirmware(spy_world(1), 0)
    info = fw.handle(p.packet(p.PORT_PARAM, 0, bytes((p.TOC_INFO_V2,))), 0.0)[0]
    count, crc = struct.unpack_from("<HI", info, 2)
    assert count == len(fw.param_entries) and crc == p.toc_crc(fw.param_entries)
    k = fw.param_entries.index(next(e for e in fw.param_entries if e.full == "stabilizer.estimator"))
    write = fw.handle(p.packet(p.PORT_PARAM, 2, struct.pack("<HB", k, 2)), 0.0)[0]
    assert write[1:] == struct.pack("<HB", k, 2) and fw.param("stabilizer.estimator") == 2
    ro = next(i for i, e in enumerate(fw.param_entries) if e.read_only)
    before = fw.param_values[ro]
    fw.handle(p.packet(p.PORT_PARAM, 2, struct.pack("<HI", ro, 7)), 0.0)
    assert fw.param_values[ro] == before  # read-only parameters ignore writes
