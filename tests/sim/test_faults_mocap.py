"""Simulated mocap (noise, latency, dropouts) and every fault kind's observable effect."""
from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.core.errors import ConfigError
from groundstation.core.schema import load
from sim.config import FaultSpec, SimConfig
from sim.errors import SimError
from sim.mocap import SimMocap
from tests.sim.helpers import hold_position, kinds, make_world, run


def test_config_loads_from_a_sim_table_and_validates():
    assert load(SimConfig, {}, "demo.toml") == SimConfig()
    cfg = load(SimConfig, {"physics_rate": 500, "mocap_noise": 0.001, "extra_mass": 0.004,
                           "faults": [{"kind": "gust", "drone": "cf1", "at": 2.0, "duration": 1.0,
                                       "magnitude": 3.0, "direction": [0.0, 1.0, 0.0]}]}, "demo.toml")
    assert cfg.physics_rate == 500 and cfg.faults[0].direction == (0.0, 1.0, 0.0)
    assert math.isinf(load(FaultSpec, {"kind": "link_loss", "drone": "cf1", "at": 1.0}, "x").duration)
    for bad, field in (({"physics_rate": 100}, "physics_rate"), ({"mocap_dropout": 1.5}, "mocap_dropout"),
                       ({"faults": [{"kind": "lightning", "drone": "a", "at": 0.0}]}, "faults[0].kind"),
                       ({"faults": [{"kind": "packet_loss", "drone": "a", "at": 0.0, "magnitude": 2.0}]},
                        "faults[0].magnitude"),
                       ({"physics_rat": 1000}, "physics_rat")):
        with pytest.raises(ConfigError, match=field.replace("[", r"\[").replace("]", r"\]")):
            load(SimConfig, bad, "demo.toml")
    with pytest.raises(SimError, match="no drone named"):
        make_world(1).inject(FaultSpec("gust", "cf9", 0.0))


def test_extra_mass_raises_the_hover_thrust():
    w = make_world(1, extra_mass=0.005)
    assert w.params.mass == pytest.approx(0.034)
    hold_position(w, np.array([[0.0, 0.0, 0.5]]), 5.0)
    assert w.motor_pwm.mean() == pytest.approx(42700, rel=0.015)


def test_mocap_noise_latency_and_rate():
    w = make_world(1, z0=0.0, mocap_noise=0.002, mocap_latency=0.03, mocap_rate=100.0)
    mc = SimMocap(w)
    assert mc.latest() == {}  # the frame of t = 0 arrives at t = latency
    zs, lags, ts = [], [], []
    w.advance(0.02)
    assert mc.latest() == {}
    for k in range(3, 203):
        w.advance(k * 0.01)
        p = mc.latest()["cf1"]
        zs.append(p.position[2])
        lags.append(w.t - p.t)
        ts.append(p.t)
    assert np.std(zs) == pytest.approx(0.002, rel=0.25) and abs(np.mean(zs)) < 0.0005
    assert np.allclose(lags[5:], 0.03, atol=1e-9)
    assert len(set(ts)) >= 195  # a new frame every 10 ms
    q = mc.latest()["cf1"].quaternion
    assert abs(np.linalg.norm(q) - 1) < 1e-12 and q[3] > 0.999


def test_mocap_random_dropouts():
    w = make_world(2, mocap_dropout=0.3, mocap_latency=0.0)
    mc = SimMocap(w)
    fresh = 0
    for k in range(400):
        w.advance((k + 1) * 0.01)
        fresh += sum(p.t == pytest.approx(w.t) for p in mc.latest().values())
    assert fresh / 800 == pytest.approx(0.7, abs=0.06)


def test_fault_mocap_dropout_hides_the_body_and_raises_events():
    w = make_world(2, mocap_latency=0.0, faults=[FaultSpec("mocap_dropout", "cf2", at=1.0, duration=1.0)])
    mc = SimMocap(w)
    seen = []
    for k in range(300):
        w.advance((k + 1) * 0.01)
        poses = mc.latest()
        seen.append((poses["cf1"].t, poses["cf2"].t))
    seen = np.array(seen)
    assert seen[150, 1] == pytest.approx(0.99, abs=0.011) and seen[150, 0] == pytest.approx(1.51)
    assert seen[-1, 1] == pytest.approx(3.0)
    ev = [(e.kind, e.drone, round(e.t, 2)) for e in w.drain_events()]
    assert ("fault_injected", "cf2", 1.0) in ev and ("fault_cleared", "cf2", 2.0) in ev
    assert ("mocap_dropout", "cf2", 1.09) in ev and ("mocap_recovered", "cf2", 2.0) in ev  # 0.1 s unseen


def test_fault_packet_loss_drops_about_that_fraction_of_packets():
    w = make_world(1, faults=[FaultSpec("packet_loss", "cf1", at=0.0, magnitude=0.4)])
    got = [w.send_position_setpoint(0, 0, 0, 0.5, 0) for _ in range(2000)]
    assert np.mean(got) == pytest.approx(0.6, abs=0.04)


def test_fault_link_loss_silences_commands_and_the_watchdog_acts():
    w = make_world(1, faults=[FaultSpec("link_loss", "cf1", at=3.0, duration=5.0)])
    hold_position(w, np.array([[0.0, 0.0, 0.4]]), 3.0)
    assert w.onboard_state(0) == "flying"
    hold_position(w, np.array([[0.0, 0.0, 0.4]]), 2.6)  # still streaming, nothing arrives
    assert w.onboard_state(0) in ("watchdog_cut", "crashed")
    assert {"fault_injected", "watchdog_level", "watchdog_cut"} <= set(kinds(w.drain_events()))
    assert not w.link_up(0)


def test_fault_motor_failure_makes_the_drone_fall_out_of_the_sky():
    w = make_world(2, faults=[FaultSpec("motor_failure", "cf1", at=3.0, magnitude=1.0, motor=1)])
    hold_position(w, np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]]), 3.0)
    assert w.onboard_state(0) == "motor_fault"
    hold_position(w, np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]]), 2.0, ramp=0)
    assert w.positions[0, 2] < 0.1 or np.linalg.norm(w.positions[0] - [0, 0, 1]) > 0.5
    assert abs(w.positions[1, 2] - 1.0) < 0.08  # the healthy one holds


def test_fault_battery_drop_lowers_voltage_and_caps_thrust():
    w = make_world(1, faults=[FaultSpec("battery_drop", "cf1", at=4.0, magnitude=1.6)])
    hold_position(w, np.array([[0.0, 0.0, 1.0]]), 4.0)
    v0, z0 = w.battery_v[0], w.positions[0, 2]
    assert 3.6 < v0 < 4.1
    hold_position(w, np.array([[0.0, 0.0, 1.0]]), 1.5, ramp=0)
    assert w.battery_v[0] < v0 - 1.5
    assert w.positions[0, 2] < z0 - 0.2  # battery compensation cannot give hover thrust at ~2.2 V


def test_battery_sags_with_load_and_time():
    from sim.firmware import F_SOC

    w = make_world(2, spacing=1.0)
    run(w, 0.5)
    rest = w.battery_v.copy()
    run(w, 3.0, lambda w_: w_.send_position_setpoint(0, 0.0, 0.0, 1.0, 0.0))  # cf2 stays idle
    assert w.battery_v[0] < rest[0] - 0.25  # flying: ~2 A through ~0.18 ohm
    assert w.battery_v[1] > w.battery_v[0] + 0.25
    soc0 = w.fw[:, F_SOC].copy()  # state of charge falls with the current drawn
    run(w, 3.0, lambda w_: w_.send_position_setpoint(0, 0.0, 0.0, 1.0, 0.0))
    used = soc0 - w.fw[:, F_SOC]
    assert used[0] > 5 * used[1] > 0


def test_fault_gust_pushes_the_drone_downwind():
    def max_dx(faults):
        w = make_world(1, faults=faults)
        hold_position(w, np.array([[0.0, 0.0, 1.0]]), 4.0)
        traj = hold_position(w, np.array([[0.0, 0.0, 1.0]]), 2.0, ramp=0)
        return max(p[0, 0] for p in traj) - min(p[0, 0] for p in traj)

    calm = max_dx([])
    windy = max_dx([FaultSpec("gust", "cf1", at=4.0, duration=1.0, magnitude=4.0)])
    assert calm < 0.005 and windy > 0.03


def test_inject_at_run_time_and_events_drain_once():
    w = make_world(1)
    run(w, 0.5)
    w.inject(FaultSpec("battery_drop", "cf1", at=0.0, duration=0.2, magnitude=1.0))  # "at" in the past: now
    run(w, 0.5)
    ev = w.drain_events()
    assert [(e.kind, round(e.t, 2)) for e in ev] == [("fault_injected", 0.5), ("fault_cleared", 0.7)]
    assert w.drain_events() == []


def test_mocap_noise_drawn_a_few_frames_at_a_time_is_the_same_stream(monkeypatch):
    """The self-fed estimators' noise rows come 16 frames at a time (256 frames of 100 drones
    took ~1.3 ms in one tick): the same numbers in the same order, the same flight."""
    import sim.world

    def flight(frames: int) -> np.ndarray:
        monkeypatch.setattr(sim.world, "NOISE_FRAMES", frames)
        w = make_world(3, z0=0.0, mocap_noise=0.002)
        return np.array(hold_position(w, w.positions + [0.0, 0.0, 0.5], 6.0))  # 600 frames: refills of both

    one_big, small = flight(256), flight(16)
    assert np.array_equal(one_big, small)
    assert np.ptp(one_big[:, :, 2]) > 0.4  # it flew
