"""The station over the real Crazyflie driver (cflib) against simulated Crazyflies on CRTP
links: the pre-flight check refuses a take-off on a low battery, and allows a good one."""
from __future__ import annotations

import pytest

from groundstation.app.config import load_config
from groundstation.app.station import Station
from groundstation.core.errors import UserError
from groundstation.loop.statemachine import State
from sim.crtp.server import free_udp_ports


def sitl_config(tmp_path, soc: float):
    ports = free_udp_ports(2)
    text = f"""
[arena]
size = [4.0, 4.0]
resolution = 0.05
[mocap]
kind = "sim"
[sim]
battery_soc = {soc}
[recording]
enabled = false
""" + "".join(f'[[drone]]\nname = "cf{k + 1}"\ndriver = "crazyflie"\nuri = "udp://127.0.0.1:{p}"\nstart = [{0.5 + k}, 0.5, 0.0]\n'
              for k, p in enumerate(ports))
    path = tmp_path / "sitl.toml"
    path.write_text(text)
    return load_config(path)


def arrived(f) -> bool:
    """Telemetry (a battery reading) and a mocap pose have arrived (slower on a loaded machine)."""
    return f.tick_count > 50 and f.telemetry[0].battery_v > 0 and f.last_pose_t[0] > -1e9


@pytest.mark.timeout(300)
def test_preflight_refuses_low_battery_then_flies_a_good_one(tmp_path):
    low = Station(sitl_config(tmp_path, soc=0.02), "sitl", bus=False, record=False)
    try:
        low.start()
        low.run(arrived, max_time=20)
        with pytest.raises(UserError, match="pre-flight check failed: cf1: battery"):
            low.fleet.takeoff(0)
        assert low.fleet.states[0] == State.IDLE
    finally:
        low.shutdown()
    good = Station(sitl_config(tmp_path, soc=1.0), "sitl", bus=False, record=False)
    try:
        good.start()
        good.run(arrived, max_time=20)
        good.fleet.takeoff(0)
        good.run(lambda f: f.states[0] == State.HOVERING, max_time=20)
    finally:
        good.shutdown()
    assert good.fleet.states[0] == State.IDLE
