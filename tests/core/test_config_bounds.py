"""Config files (issue 16): every documented bound enforced at load with the file and field named;
`check` catches what `run` would trip on (URI syntax and radio numbers, ports, json5 values, a
fleet the loop cannot tick at its rate on this machine); a hypothesis fuzz of numeric fields:
each value is refused naming its field, or the station builds and ticks with it."""
from __future__ import annotations

import copy
import math
import textwrap

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from groundstation.app.cli import main
from groundstation.app.config import StationConfig, load_config
from groundstation.core import schema
from groundstation.core.errors import ConfigError, UserError

BASE = """
[arena]
size = [4.0, 4.0]
resolution = 0.1
[recording]
enabled = false
[bus]
listen = ["tcp/127.0.0.1:{port}"]
[[drone]]
name = "cf1"
start = [1.0, 1.0, 0.0]
[[drone]]
name = "cf2"
start = [3.0, 1.0, 0.0]
"""


def _write(tmp_path, text: str, port: int = 7447):
    p = tmp_path / "cfg.toml"
    p.write_text(textwrap.dedent(BASE.format(port=port)) + textwrap.dedent(text))
    return p


def _set(text: str, table: str, line: str) -> str:
    """`text` with `line` added to the (first) `[table]`; the table is appended when absent."""
    head = f"[{table}]\n"
    return text.replace(head, head + line + "\n", 1) if head in text else text + f"\n{head}{line}\n"


@pytest.mark.parametrize("edit, field", [
    (("drone", 'driver = "crazyflie"\nuri = "radio://banana/split"'), "drone[0].uri"),
    (("drone", 'driver = "crazyflie"\nuri = "radio://16/80/2M/E7E7E7E701"'), "drone[0].uri"),
    (("drone", 'driver = "crazyflie"\nuri = "radio://0/126/2M/E7E7E7E701"'), "drone[0].uri"),
    (("drone", 'driver = "crazyflie"\nuri = "radio://0/80/3M/E7E7E7E701"'), "drone[0].uri"),
    (("drone", 'driver = "crazyflie"\nuri = "udp://127.0.0.1:99999"'), "drone[0].uri"),
    (("bus", 'connect = ["tcp/127.0.0.1:99999"]'), "bus.connect[0]"),
    (("bus", 'zenoh = { "transport/link/tx/queue/batching/time_limit" = "{bad" }'), "bus.zenoh.transport/link"),
    (("bus", 'zenoh = { "no/such/key" = "1" }'), "bus.zenoh.no/such/key"),
    (("control", "vel_kp_xy = 1e308"), "control.vel_kp_xy"),
    (("control", "pos_kp_xy = 5.0"), "control.pos_kp_xy"),
    (("control", "max_speed = 1e9"), "control.max_speed"),
    (("drone.gains", "tilt_kp_xy = 1e308"), "drone[0].gains.tilt_kp_xy"),
    (("mission", "service_time = 1e308"), "mission.service_time"),
    (("station", "max_duration = 1e308"), "station.max_duration"),
    (("station", "seed = -1"), "station.seed"),
    (("mocap", 'kind = "optitrack"\nhost = "not a host"'), "mocap.host"),
    (("mocap", "connect_timeout = 0.0"), "mocap.connect_timeout"),
    (("sim", 'faults = [{kind = "gust", drone = "cf1", at = 1.0, direction = [1e-320, 0.0, 0.0]}]'), "sim.faults[0].direction"),
    (("sim", 'faults = [{kind = "gust", drone = "cf1", at = 1.0, duration = 1e308}]'), "sim.faults[0].duration"),
    (("sim", 'faults = [{kind = "gust", drone = "cf1", at = 1e307}]'), "sim.faults[0].at"),
    (("station", "rate = 10.0"), "control.vel_kp_xy"),  # 6 1/s at 10 Hz: gain / rate 0.6 > 0.5
])
def test_bounds_are_enforced_at_load_naming_file_and_field(tmp_path, edit, field, capsys):
    table, line = edit
    text = textwrap.dedent(BASE.format(port=7447))
    if table == "drone":
        text = text.replace('name = "cf1"\n', 'name = "cf1"\n' + line + "\n", 1)
        if "crazyflie" in line:
            text += '\n[mocap]\nkind = "optitrack"\nhost = "192.0.2.1"\n'
    elif table == "drone.gains":
        text = text.replace('start = [1.0, 1.0, 0.0]\n', 'start = [1.0, 1.0, 0.0]\ngains = { ' + line + ' }\n', 1)
    else:
        text = _set(text, table, line)
    p = tmp_path / "cfg.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_config(p)
    assert f"{p}: {field}" in str(err.value) and "\n" not in str(err.value), str(err.value)
    assert main(["check", "--no-timing", str(p)]) == 2  # check refuses it too, in one line
    out = capsys.readouterr().err.strip().splitlines()
    assert len(out) == 1 and field in out[0], out


def test_valid_radio_uris_pass(tmp_path):
    text = textwrap.dedent(BASE.format(port=7447)).replace(
        'name = "cf1"\n', 'name = "cf1"\ndriver = "crazyflie"\nuri = "radio://0/80/2M/E7E7E7E701"\n').replace(
        'name = "cf2"\n', 'name = "cf2"\ndriver = "crazyflie"\nuri = "radio://1/125/250K/E7E7E7E702?rate_limit=100"\n')
    p = tmp_path / "ok.toml"
    p.write_text(text + '\n[mocap]\nkind = "optitrack"\nhost = "192.168.1.10"\n')
    cfg = load_config(p)
    assert cfg.drones[1].uri.endswith("rate_limit=100")


def test_check_refuses_a_listen_address_that_is_not_this_machines(tmp_path, capsys):
    p = tmp_path / "cfg.toml"
    p.write_text(textwrap.dedent(BASE.format(port=7447)).replace("tcp/127.0.0.1:7447", "tcp/192.0.2.1:7447"))
    assert main(["check", "--no-timing", str(p)]) == 2
    err = capsys.readouterr().err
    assert "bus.listen[0]" in err and "not an address of this machine" in err


def test_check_warns_when_the_listen_port_is_taken(tmp_path, port, capsys):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", port))
        s.listen()
        assert main(["check", "--no-timing", str(_write(tmp_path, "", port))]) == 0
    assert "in use now" in capsys.readouterr().out


def test_check_refuses_a_fleet_the_loop_cannot_tick_at_its_rate(tmp_path, capsys):
    """The issue's 1000 drones at 100 Hz, at the loop's highest rate to keep the test short: 960
    drones at 500 Hz (a tick plus its physics: ~3.7 ms of the 2 ms budget on the fastest host this
    ran on; 80 drones, then 480, once enough, fit in it as the loop's per-tick work got cheaper)."""
    k = 32
    drones = "".join(f'[[drone]]\nname = "d{i}"\nstart = [{1.0 + (i % k) * 0.8:.2f}, {1.0 + (i // k) * 0.8:.2f}, 0.0]\n'
                     for i in range(960))
    p = tmp_path / "big.toml"
    p.write_text(f"[station]\nrate = 500.0\n[arena]\nsize = [28.0, 28.0]\nresolution = 0.2\n[recording]\nenabled = false\n"
                 f"{drones}")
    assert main(["check", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{p}: station.rate: the loop cannot tick 960 drone(s) at 500 Hz" in err[0], err
    assert "budget" in err[0] and "fewer drones" in err[0]


def test_check_times_a_small_fleet_and_says_so(tmp_path, capsys):
    assert main(["check", str(_write(tmp_path, ""))]) == 0
    out = capsys.readouterr().out
    assert "timing" in out and "ms budget" in out  # (a warning when this machine is busy, never a refusal)


# ---- the fuzz: numeric fields at extreme values ---------------------------------------------------
FIELDS = [("station", "rate"), ("station", "takeoff_height"), ("station", "takeoff_speed"), ("station", "max_duration"),
          ("station", "seed"), ("control", "vel_kp_xy"), ("control", "pos_kp_z"), ("control", "tilt_kd_xy"),
          ("control", "yaw_kp"), ("control", "max_speed"), ("control", "avoidance_radius"), ("control", "mass"),
          ("mission", "service_time"), ("mission", "event_rate"), ("mission", "first_event"), ("recording", "flush_interval"),
          ("sim", "mocap_latency"), ("sim", "physics_rate"), ("sim", "extra_mass"), ("mocap", "connect_timeout"),
          ("safety.geofence", "margin"), ("safety.battery", "low_v"), ("safety.mocap_loss", "hover_time"),
          ("radio", "setpoint_hz"), ("radio", "pose_hz")]
VALUES = st.one_of(st.sampled_from([1e308, -1e308, 1e-320, 0.0, -0.0, -1.0, 1e6, 2**63, -(2**53), 0.5, 3.0, 50.0]),
                   st.floats(allow_nan=False, allow_infinity=False), st.integers(-10**20, 10**20))
BASE_DATA = {"arena": {"size": [4.0, 4.0], "resolution": 0.1}, "recording": {"enabled": False},
             "drone": [{"name": "cf1", "start": [1.0, 1.0, 0.0]}, {"name": "cf2", "start": [3.0, 1.0, 0.0]}]}


@settings(max_examples=60, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(picks=st.lists(st.tuples(st.sampled_from(FIELDS), VALUES), min_size=1, max_size=2))
def test_fuzz_numeric_fields_are_refused_naming_the_field_or_the_station_runs(picks):
    data = copy.deepcopy(BASE_DATA)
    for (table, name), value in picks:
        node = data
        for part in table.split("."):
            node = node.setdefault(part, {})
        node[name] = value
    try:
        cfg = schema.load(StationConfig, data, "fuzz.toml")
    except UserError as exc:
        text = str(exc)
        assert text.startswith("fuzz.toml: ") and "\n" not in text
        named = [f"{t}.{n}" for (t, n), _ in picks]
        # the refusal names a field it concerns (a cross-check may name the partner field)
        assert any(f in text for f in named) or any(n in text for (_, n), _ in picks), (text, named)
        return
    for (table, name), value in picks:  # accepted: what was set is what the section holds, finite
        node = cfg
        for part in table.split("."):
            node = getattr(node, part)
        v = getattr(node, name)
        assert math.isfinite(v) and v == value
    from groundstation.app.station import Station

    st_ = Station(cfg, "fuzz", bus=False, record=False)
    try:
        st_.start()
        st_.run(lambda fl: fl.tick_count >= 3)
        assert np.all(np.isfinite(st_.backend.world.positions))
    finally:
        st_.shutdown(land_timeout=1.0)


def test_a_listen_port_out_of_range_is_refused_naming_bus_listen(tmp_path, capsys):
    p = _write(tmp_path, "", port=99999)
    assert main(["check", "--no-timing", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{p}: bus.listen[0]" in err[0] and "99999" in err[0], err
