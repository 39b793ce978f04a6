"""Mocap driver: body-to-drone mapping, timestamps, dropouts, frame rate; the library's
connection is faked at its boundary (connect / waitForNextFrame / rigidBodies) only."""
from __future__ import annotations

import queue
import time
from types import SimpleNamespace

import numpy as np
import pytest

from drivers.mocap import MocapPoseSource


def body(x, y, z, qx=0.0, qy=0.0, qz=0.0, qw=1.0):
    return SimpleNamespace(position=np.array([x, y, z], dtype=np.float32),
                           rotation=SimpleNamespace(x=qx, y=qy, z=qz, w=qw))


class FakeConnection:
    """Stands in for motioncapture.MotionCapture: frames are pushed by the test."""

    def __init__(self):
        self.frames: queue.Queue = queue.Queue()
        self.rigidBodies = {}
        self.now = 0.0
        self.consumed = 0

    def waitForNextFrame(self):
        t, frame = self.frames.get(timeout=5)
        self.now, self.rigidBodies = t, frame

    def clock(self):
        return self.now


def _source(conn, **kw):
    seen = {}

    def connect(kind, options):
        seen.update(kind=kind, options=options)
        return conn

    src = MocapPoseSource("optitrack", "10.0.0.5", {"cf1": "body_a", "cf2": "body_b"}, {"numPoints": 3},
                          clock=conn.clock, connect=connect, **kw)
    return src, seen


def _push(conn, src, t, frame):
    n = src.health(t).frames
    conn.frames.put((t, frame))
    deadline = time.monotonic() + 5
    while src.health(t).frames == n and time.monotonic() < deadline:
        time.sleep(0.001)


def test_mapping_timestamps_and_options():
    conn = FakeConnection()
    src, seen = _source(conn)
    try:
        assert seen == {"kind": "optitrack", "options": {"numPoints": "3", "hostname": "10.0.0.5"}}
        _push(conn, src, 1.00, {"body_a": body(1, 2, 0.5, 0, 0, 0.7071068, 0.7071068), "body_b": body(3, 1, 0)})
        poses = src.latest()
        assert set(poses) == {"body_a", "body_b"}
        assert poses["body_a"].t == 1.00 and np.allclose(poses["body_a"].position, [1, 2, 0.5])
        assert np.allclose(poses["body_a"].quaternion, [0, 0, 0.7071068, 0.7071068], atol=1e-6)
        by_drone = src.by_drone()
        assert np.allclose(by_drone["cf2"].position, [3, 1, 0])
    finally:
        src.close()
        conn.frames.put((9.0, {}))


def test_dropped_body_reported_and_recovered_and_unknown_bodies_listed():
    conn = FakeConnection()
    src, _ = _source(conn, dropout=0.1)
    try:
        _push(conn, src, 0.00, {"body_a": body(0, 0, 0), "body_b": body(1, 0, 0), "cf_3": body(2, 0, 0)})
        for k in range(1, 16):  # body_b occluded (NaN) then missing, 10 ms frames
            b = {"body_b": body(np.nan, np.nan, np.nan)} if k < 5 else {}
            _push(conn, src, k * 0.01, {"body_a": body(0, 0, k * 0.01), **b})
        h = src.health(0.15)
        assert h.dropped == ["body_b"] and h.never_seen == []
        assert h.age["body_b"] == pytest.approx(0.15) and h.age["body_a"] == pytest.approx(0.0)
        assert h.unexpected == ["cf_3"]  # tracked but not configured: a misnamed body shows here
        assert src.latest()["body_b"].t == 0.0  # the stale pose keeps its old time stamp
        _push(conn, src, 0.16, {"body_a": body(0, 0, 0.16), "body_b": body(1, 0, 0.2)})
        assert src.health(0.16).dropped == []
        assert src.latest()["body_b"].t == 0.16
    finally:
        src.close()
        conn.frames.put((9.0, {}))


def test_never_seen_body_is_dropped_and_absent():
    conn = FakeConnection()
    src, _ = _source(conn)
    try:
        _push(conn, src, 0.5, {"body_a": body(0, 0, 0)})
        h = src.health(0.5)
        assert h.never_seen == ["body_b"] and "body_b" in h.dropped and "body_b" not in src.latest()
    finally:
        src.close()
        conn.frames.put((9.0, {}))


def test_frame_rate_measured():
    conn = FakeConnection()
    src, _ = _source(conn)
    try:
        for k in range(150):  # 120 Hz for 1.25 s
            _push(conn, src, k / 120.0, {"body_a": body(0, 0, 0)})
        assert src.health(149 / 120.0).frame_rate == pytest.approx(120.0, rel=1e-6)
    finally:
        src.close()
        conn.frames.put((9.0, {}))


def test_real_library_mock_kind():
    """The library's own `mock` system (static bodies at 100 Hz) through the driver."""
    src = MocapPoseSource("mock", "", {"cf1": "cf1"},
                          {"rigid_bodies": "cf1(1.0,2.0,0.5,1,0,0,0);other(0,0,0,1,0,0,0)", "frequency": "100"})
    try:
        deadline = time.monotonic() + 5
        while src.health().frames < 30 and time.monotonic() < deadline:
            time.sleep(0.02)
        h = src.health()
        assert h.frames >= 30 and 20.0 < h.frame_rate < 150.0  # 100 Hz nominal; loaded CI machines lag
        assert np.allclose(src.latest()["cf1"].position, [1.0, 2.0, 0.5])
        assert h.unexpected == ["other"] and h.dropped == []
    finally:
        src.close()


def test_unknown_kind_refused():
    with pytest.raises(ValueError, match="not one of"):
        MocapPoseSource("kinect", "", {})
