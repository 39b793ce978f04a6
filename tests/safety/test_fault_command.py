"""`groundstation fault`: CLI -> bus -> station handler -> SimWorld.inject; refused on real drones."""
from __future__ import annotations

import argparse
import threading
import time
from types import SimpleNamespace

import pytest

from groundstation.app.cli import main
from groundstation.app.commands.fault import build_command, fault_handler
from groundstation.app.station import Station
from groundstation.bus import messages as msg
from groundstation.core.errors import UserError
from tests.safety.harness import station_config


def _station(**kw) -> Station:
    st = Station(station_config(n=2, **kw), "test", bus=False, record=False)
    st.handlers.setdefault("fault", fault_handler(st))
    return st


def test_handler_injects_into_the_world():
    st = _station()
    try:
        st.start()
        st.run(lambda fl: fl.clock.now() >= 0.5)
        reply = st.fleet_command(msg.Command(action="fault", args={"drone": "cf2", "kind": "link_loss", "duration": 0.5}))
        assert reply.ok and reply.data["fault"]["at"] == pytest.approx(0.5, abs=0.02)
        st.run(lambda fl: fl.clock.now() >= 0.6)
        assert not st.backend.world.link_up(1) and st.backend.world.link_up(0)
        st.run(lambda fl: fl.clock.now() >= 1.2)
        assert st.backend.world.link_up(1)
    finally:
        st.shutdown()


@pytest.mark.parametrize("args, match", [
    ({"drone": "cf9", "kind": "gust"}, "unknown drone"),
    ({"drone": "cf1", "kind": "meteor"}, "kind"),
    ({"drone": "cf1", "kind": "motor_failure", "motor": 7}, "motor"),
    ({"drone": "cf1", "kind": "mocap_dropout", "magnitude": 1.5}, "magnitude"),
    ({"drone": "cf1", "kind": "gust", "duration": -2}, "duration"),
    ({"drone": "cf1", "kind": "gust", "delay": "soon"}, "delay"),
    ({"drone": "cf1", "kind": "gust", "direction": [0, 0, 0]}, "direction"),
    ({"drone": "cf1", "kind": "gust", "rm": "-rf"}, "unknown argument"),
])
def test_bad_fault_arguments_are_refused_without_side_effect(args, match):
    st = _station()
    try:
        n0 = len(st.backend.world.faults.faults)
        with pytest.raises(UserError, match=match):
            st.fleet_command(msg.Command(action="fault", args=args))
        assert len(st.backend.world.faults.faults) == n0
    finally:
        st.shutdown()


def test_refused_on_real_drones():
    fake = SimpleNamespace(backend=SimpleNamespace(world=None), clock=None, fleet=None)
    reply = fault_handler(fake)(msg.Command(action="fault", args={"drone": "cf1", "kind": "gust"}))
    assert not reply.ok and "real drones" in reply.message


def test_cli_arguments_are_checked():
    ns = argparse.Namespace(drone="cf1", kind="gust", duration=-1.0, magnitude=1.0, motor=1, direction=None, delay=0.0)
    with pytest.raises(UserError, match="duration"):
        build_command(ns)
    ns.duration, ns.magnitude = 2.0, float("nan")
    with pytest.raises(UserError, match="magnitude"):
        build_command(ns)


@pytest.mark.timeout(60)
def test_cli_over_the_bus(port, capsys):
    cfg = station_config(n=2, bus={"listen": [f"tcp/127.0.0.1:{port}"]})
    st = Station(cfg, "test", bus=True, record=False, realtime=True)
    st.handlers.setdefault("fault", fault_handler(st))
    stop = threading.Event()
    st.start()
    loop = threading.Thread(target=lambda: st.run(lambda fl: stop.is_set()), daemon=True)
    loop.start()
    try:
        deadline = time.monotonic() + 20
        while st.fleet.tick_count < 5 and time.monotonic() < deadline:  # first ticks load the sim kernels
            time.sleep(0.05)
        rc = main(["fault", "cf1", "battery_drop", "--magnitude", "0.5", "--duration", "3",
                   "--connect", f"tcp/127.0.0.1:{port}"])
        out = capsys.readouterr().out
        assert rc == 0 and out.startswith("ok: battery_drop on cf1"), out
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline and st.backend.world.battery(0) > st.backend.world.battery(1) - 0.3:
            time.sleep(0.05)
        assert st.backend.world.battery(0) < st.backend.world.battery(1) - 0.3
        assert main(["fault", "cf7", "gust", "--connect", f"tcp/127.0.0.1:{port}"]) == 1
        assert "unknown drone" in capsys.readouterr().out
    finally:
        stop.set()
        loop.join(5)
        st.shutdown()
