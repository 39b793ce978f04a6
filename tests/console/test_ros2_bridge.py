"""ROS 2 over rmw_zenoh: CDR PoseStamped payload, key expression, attachment and liveliness tokens."""
from __future__ import annotations

import re
import struct
import threading
import time

import numpy as np
import pytest
import zenoh
import zenoh.ext as ze

from groundstation.app.config import BusSection
from groundstation.bus.session import Bus
from groundstation.interop.ros2_bridge import (
    DEFAULT_QOS,
    POSE_STAMPED_HASH,
    Ros2Bridge,
    Ros2Options,
    attachment,
    decode_pose_stamped,
    encode_pose_stamped,
    parse_attachment,
    publisher_token,
    qos_keyexpr,
    topic_keyexpr,
)
from groundstation.interop.ros2_bridge import gid as gid_of
from tests.conftest import free_port

KEY = re.compile(r"^(\d+)/((?:[A-Za-z][A-Za-z0-9_]*/)*[A-Za-z][A-Za-z0-9_]*)/geometry_msgs::msg::dds_::PoseStamped_/"
                 r"RIHS01_[0-9a-f]{64}$")


def test_cdr_layout_of_pose_stamped():
    data = encode_pose_stamped(12, 345, "world", (1.0, 2.0, 3.0), (0.0, 0.0, 0.5, 0.75))
    # encapsulation(4) | sec(4) nanosec(4) | len(4)=6 "world\0" | pad to 8 | 7 float64
    assert data[:4] == b"\x00\x01\x00\x00"
    assert struct.unpack_from("<iII", data, 4) == (12, 345, 6) and data[16:22] == b"world\x00"
    assert data[22:28] == b"\x00" * 6 and len(data) == 4 + 24 + 56
    assert struct.unpack_from("<7d", data, 28) == (1.0, 2.0, 3.0, 0.0, 0.0, 0.5, 0.75)
    d = decode_pose_stamped(data)
    assert d == {"sec": 12, "nanosec": 345, "frame_id": "world", "position": (1.0, 2.0, 3.0),
                 "orientation": (0.0, 0.0, 0.5, 0.75)}
    # a frame id whose length lands on the 8-byte boundary needs no padding
    assert len(encode_pose_stamped(0, 0, "map_fr1", (0, 0, 0), (0, 0, 0, 1))) == 4 + 24 + 56
    with pytest.raises(ValueError):
        decode_pose_stamped(b"\x00\x00\x00\x00" + data[4:])  # big-endian / other encapsulation
    with pytest.raises(ValueError):
        decode_pose_stamped(data + b"\x00")


def test_key_expressions_and_attachment_match_rmw_zenoh():
    assert topic_keyexpr(0, "/cf1/pose") == f"0/cf1/pose/geometry_msgs::msg::dds_::PoseStamped_/{POSE_STAMPED_HASH}"
    tok = publisher_token(3, "abc123", 0, 10, "/lab", "groundstation", "/lab/cf1/pose")
    assert tok == ("@ros2_lv/3/abc123/0/10/MP/%/%lab/groundstation/%lab%cf1%pose/"
                   f"geometry_msgs::msg::dds_::PoseStamped_/{POSE_STAMPED_HASH}/::,10:,:,:,,")  # depth 10 spelt out
    gid = bytes(range(16))
    att = attachment(7, 1_700_000_000_123_456_789, gid)
    # the same bytes zenoh-ext's serializer makes for (int64, int64, 16-byte sequence), as rmw_zenoh reads it
    seq, ts, g = ze.z_deserialize(tuple[ze.Int64, ze.Int64, bytes], zenoh.ZBytes(att))
    assert (int(seq), int(ts), g) == (7, 1_700_000_000_123_456_789, gid)
    assert parse_attachment(att) == (7, 1_700_000_000_123_456_789, gid)


def test_qos_fields_as_rmw_zenoh_writes_them():
    """rmw_zenoh's qos_to_keyexpr leaves a field empty when it equals rmw_zenoh's own default (reliable,
    volatile, keep_last, depth 42, infinite durations, automatic liveliness); its documented examples:
    the talker (depth 7) `::,7:,:,:,,`, the listener (depth 10) `::,10:,:,:,,`."""
    assert qos_keyexpr(depth=7) == "::,7:,:,:,,"
    assert qos_keyexpr() == DEFAULT_QOS == "::,10:,:,:,,"
    assert qos_keyexpr(depth=42) == "::,:,:,:,,"  # every field at rmw_zenoh's default
    assert qos_keyexpr(reliability=2, durability=1, history=2, depth=5) == "2:1:2,5:,:,:,,"  # best effort, transient local, keep all
    for q in (qos_keyexpr(), qos_keyexpr(reliability=2, durability=1, history=2, depth=5)):
        parts = q.split(":")  # what keyexpr_to_qos expects: 6 groups; history 2, deadline 2, lifespan 2, liveliness 3 fields
        assert [len(p.split(",")) for p in parts] == [1, 1, 2, 2, 2, 3]


def test_gid_is_xxh3_128_of_the_token_low_half_first():
    """XXH3-128 of the empty string is 99aa06d3014798d8 6001c324468d497f (xxHash's published value,
    high64 then low64); rmw_zenoh stores low64 then high64, each little-endian."""
    assert gid_of("") == bytes.fromhex("7f498d4624c30160") + bytes.fromhex("d8984701d306aa99")
    token = publisher_token(0, "1234567890abcdef1234567890abcdef", 0, 10, "/", "groundstation", "/cf1/pose")
    assert token == ("@ros2_lv/0/1234567890abcdef1234567890abcdef/0/10/MP/%/%/groundstation/%cf1%pose/"
                     f"geometry_msgs::msg::dds_::PoseStamped_/{POSE_STAMPED_HASH}/::,10:,:,:,,")
    import xxhash
    h = xxhash.xxh3_128(token.encode()).digest()  # canonical: high64 then low64, big-endian
    assert gid_of(token) == h[8:][::-1] + h[:8][::-1]
    assert gid_of(token) != gid_of(token.replace("cf1", "cf2"))


def test_bridge_publishes_poses_and_liveliness(station):
    # the bridge is its own bus client; the "ROS" session reaches it directly (an rmw_zenohd router would route)
    bridge_ep = f"tcp/127.0.0.1:{free_port()}"
    bus = Bus(BusSection(listen=[bridge_ep], connect=[station.endpoint], prefix="gs"))
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("connect/endpoints", f'["{bridge_ep}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    ros = zenoh.open(conf)  # plays the rmw_zenoh side
    samples: list[tuple[str, bytes, bytes]] = []
    lock = threading.Lock()

    def on_sample(s):
        with lock:
            samples.append((str(s.key_expr), s.payload.to_bytes(), s.attachment.to_bytes() if s.attachment else b""))

    sub = ros.declare_subscriber("7/**", on_sample)
    bridge = Ros2Bridge(bus, Ros2Options(domain=7, namespace="/lab"))
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 10:
            with lock:
                keys = {k for k, _, _ in samples}
            if len(keys) >= 3 and len(samples) >= 30:
                break
            time.sleep(0.05)
        tokens = sorted(str(r.ok.key_expr) for r in ros.liveliness().get("@ros2_lv/7/**", timeout=3.0) if r.ok)
    finally:
        bridge.close()
        sub.undeclare()
        ros.close()
        bus.close()
    with lock:
        got = list(samples)
    keys = sorted({k for k, _, _ in got})
    assert keys == [f"7/lab/{n}/pose/geometry_msgs::msg::dds_::PoseStamped_/{POSE_STAMPED_HASH}" for n in ("cf1", "cf2", "cf3")]
    assert all(KEY.match(k) for k in keys)
    cf2 = [(decode_pose_stamped(p), parse_attachment(a)) for k, p, a in got if "/cf2/" in k]
    assert len(cf2) >= 5
    for pose, (seq, ts, gid) in cf2:
        assert pose["frame_id"] == "world"
        assert pose["position"][:2] == pytest.approx((2.0, 0.5))  # where the fake station keeps cf2
        assert pose["orientation"][2] == pytest.approx(np.sin(0.15), abs=1e-9)  # yaw 0.3 rad: z = sin(yaw / 2)
        assert abs(pose["sec"] + pose["nanosec"] / 1e9 - time.time()) < 30
        assert abs(ts / 1e9 - (pose["sec"] + pose["nanosec"] / 1e9)) < 1e-6
    seqs = [s for _, (s, _, _) in cf2]
    assert seqs == sorted(seqs) and seqs[0] >= 1 and len(set(seqs)) == len(seqs)
    assert len({g for _, (_, _, g) in cf2}) == 1
    zid = str(bus.session.info.zid())
    assert f"@ros2_lv/7/{zid}/0/0/NN/%/%lab/groundstation" in tokens
    for n in ("cf1", "cf2", "cf3"):
        assert any(t.startswith(f"@ros2_lv/7/{zid}/0/") and f"/MP/%/%lab/groundstation/%lab%{n}%pose/" in t for t in tokens), tokens
    # every publisher token ends in rclcpp's default QoS as rmw_zenoh writes it (depth 10 spelt out: rmw_zenoh's
    # own default is 42), and each sample's GID is the one rmw_zenoh derives from that token
    pub_tokens = [t for t in tokens if "/MP/" in t]
    assert len(pub_tokens) == 3 and all(t.endswith(f"/{POSE_STAMPED_HASH}/::,10:,:,:,,") for t in pub_tokens)
    cf2_token = next(t for t in pub_tokens if "%cf2%" in t)
    assert cf2[0][1][2] == gid_of(cf2_token)
