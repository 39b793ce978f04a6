"""Access control on the bus: a Zenoh router with TLS, user/password and ACL on loopback.

The station is authenticated; a peer without credentials (or with a wrong password, or
without TLS) cannot even open a session; an authenticated viewer reads telemetry but its
commands and setpoints go nowhere; an authenticated operator's commands are served.
"""
from __future__ import annotations

import json
import threading
import time

import pytest

from groundstation.app.config import BusSection
from groundstation.app.station import Station
from groundstation.bus import messages as msg
from groundstation.bus.session import Bus
from groundstation.core import schema
from groundstation.core.errors import UserError
from groundstation.interop.access import acl_config, generate_lab, router_json5
from groundstation.loop.statemachine import State
from tests.conftest import free_port
from tests.safety.harness import station_config


def bus_of(path) -> BusSection:
    return schema.load(BusSection, schema.read_toml(path)["bus"], str(path), "bus")


def wait_for(cond, timeout: float = 5.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


def test_acl_roles_are_deny_by_default():
    acl = acl_config("gs", ["station"], ["alice"], ["bob"])
    assert acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    pol = {p["subjects"][0]: set(p["rules"]) for p in acl["policies"]}
    assert pol["viewers"] == {"read_declare", "read_data"}  # no put, no query
    assert "query" in rules["command_query"]["messages"] and rules["command_query"]["flows"] == ["ingress"]
    assert set(rules["command_query"]["key_exprs"]) == {"gs/drone/*/cmd", "gs/fleet/cmd", "gs/events/new"}
    assert not any("put" in rules[r]["messages"] and "ingress" in rules[r]["flows"] for r in pol["operators"])


def test_generated_files(tmp_path):
    lab = generate_lab(tmp_path / "lab", port=7555, operators=["alice"], viewers=["bob"], tls=False)
    assert (lab.folder / "credentials.txt").stat().st_mode & 0o077 == 0
    assert bus_of(lab.router_toml).zenoh["transport/auth/usrpwd/dictionary_file"]
    st = bus_of(lab.station_toml)
    assert st.mode == "client" and st.listen == [] and st.connect == ["tcp/127.0.0.1:7555"]
    assert json.loads(st.zenoh["transport/auth/usrpwd"])["user"] == "station"
    conf = json.loads(router_json5(["tcp/127.0.0.1:7555"], bus_of(lab.router_toml).zenoh))
    assert conf["mode"] == "router" and conf["access_control"]["enabled"] is True
    with pytest.raises(UserError):
        generate_lab(tmp_path / "bad", operators=["station"])


@pytest.mark.timeout(90)
def test_only_authenticated_roles_reach_the_station(tmp_path):
    port = free_port()
    lab = generate_lab(tmp_path / "lab", host="127.0.0.1", port=port, operators=["alice"], viewers=["bob"], tls=True)
    rb = bus_of(lab.router_toml)
    router = Bus(BusSection(mode="peer", listen=rb.listen, connect=[], prefix=rb.prefix, zenoh=rb.zenoh),
                 listen=rb.listen, mode="router")
    sb = bus_of(lab.station_toml)
    cfg = station_config(n=1, bus={"mode": "client", "listen": [], "connect": sb.connect, "prefix": sb.prefix,
                                   "zenoh": dict(sb.zenoh)})
    st = Station(cfg, "test", bus=True, record=False, realtime=True)
    stop = threading.Event()
    opened = [router]
    loop = None
    try:
        st.start()
        loop = threading.Thread(target=lambda: st.run(lambda fl: stop.is_set()), daemon=True)
        loop.start()
        ca = str(lab.tls["root_ca"])
        endpoint = lab.router_endpoint

        def client(zenoh: dict) -> Bus:
            b = Bus(BusSection(mode="client", listen=[], connect=[endpoint], prefix="gs", zenoh=zenoh), listen=[])
            opened.append(b)
            return b

        # no credentials / wrong password / plain TCP to the TLS port: no session at all
        for bad in ({"transport/link/tls/root_ca_certificate": json.dumps(ca)},
                    {"transport/link/tls/root_ca_certificate": json.dumps(ca),
                     "transport/auth/usrpwd": json.dumps({"user": "alice", "password": "guess"})}):
            with pytest.raises(UserError, match="cannot open zenoh session"):
                client(bad)
        with pytest.raises(UserError):
            Bus(BusSection(mode="client", listen=[], connect=[f"tcp/127.0.0.1:{port}"], prefix="gs",
                           zenoh={"transport/auth/usrpwd": json.dumps({"user": "alice", "password": lab.passwords["alice"]})}),
                listen=[])

        alice = client(bus_of(lab.client_tomls["alice"]).zenoh)
        bob = client(bus_of(lab.client_tomls["bob"]).zenoh)
        seen_by = {"alice": [], "bob": []}
        alice.subscribe("gs/drone/cf1/setpoint", lambda k, p: seen_by["alice"].append(p))
        bob.subscribe("gs/drone/cf1/setpoint", lambda k, p: seen_by["bob"].append(p))
        states = []
        bob.subscribe("gs/drone/cf1/state", lambda k, p: states.append(msg.decode(msg.DroneState, p).state))
        assert wait_for(lambda: states and seen_by["alice"]), "authenticated clients read telemetry"

        fake_bob = msg.encode(msg.Setpoint(t=0.0, name="cf1", kind="attitude", thrust=0.55))
        fake_alice = msg.encode(msg.Setpoint(t=0.0, name="cf1", kind="attitude", thrust=0.44))
        bob.put_bytes("gs/drone/cf1/setpoint", fake_bob)
        alice.put_bytes("gs/drone/cf1/setpoint", fake_alice)
        time.sleep(0.5)
        # (a session sees its own puts locally; nobody else may)
        assert fake_bob not in seen_by["alice"] and fake_alice not in seen_by["bob"], "only the station may publish setpoints"

        with pytest.raises(UserError, match="no reply"):  # the viewer's command never reaches the station
            bob.request("gs/drone/cf1/cmd", msg.Command(action="takeoff"), timeout=1.0)
        with pytest.raises(UserError, match="no reply"):
            bob.request("gs/fleet/cmd", msg.Command(action="estop"), timeout=1.0)
        assert st.fleet.states[0] == State.IDLE

        reply = alice.request("gs/drone/cf1/cmd", msg.Command(action="takeoff"), timeout=3.0)
        assert reply.ok, reply.message
        assert wait_for(lambda: st.fleet.states[0] in (State.TAKING_OFF, State.HOVERING))
        reply = alice.request("gs/fleet/cmd", msg.Command(action="estop"), timeout=3.0)
        assert reply.ok and wait_for(lambda: st.fleet.states[0] == State.EMERGENCY)
    finally:
        stop.set()
        if loop is not None:
            loop.join(5)
        st.shutdown(land_timeout=1.0)
        for b in reversed(opened):
            b.close()
