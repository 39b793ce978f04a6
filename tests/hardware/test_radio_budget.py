"""Radio budget: per-radio load from the config, refused with the numbers when overloaded."""
from __future__ import annotations

from pathlib import Path

import pytest

from drivers.base import DriverConfigError
from drivers.radio import RadioConfig, check_budget, check_radio_budget, radio_loads, radio_of
from groundstation.core.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]


def _fleet(n: int, radio: int = 0):
    return [(f"cf{radio}{k}", f"radio://{radio}/80/2M/E7E7E7E7{k + 1:02X}") for k in range(n)]


def test_load_hand_computed_three_drones_packed():
    # 3 drones, 100 Hz setpoints, 100 Hz poses packed 2 per packet, 2 log blocks at 20 ms
    (ld,) = radio_loads(_fleet(3), RadioConfig())
    assert ld.setpoints == 300 and ld.poses == 200 and ld.pings == 30
    assert ld.logs == 300 and ld.polls == 0  # 110 up per drone already carries 110 down
    assert ld.uplink == 530 and ld.downlink == 330 and ld.overloaded


def test_overload_refused_with_numbers():
    with pytest.raises(DriverConfigError) as exc:
        check_budget(_fleet(3), RadioConfig(), "lab.toml")
    msg = str(exc.value)
    assert "lab.toml: radio: radio radio://0 (3 drones" in msg
    assert "530 packets/s up" in msg and "setpoints 300" in msg and "poses 200" in msg and "capacity 500" in msg


def test_packing_and_rates_make_it_fit():
    unpacked = radio_loads(_fleet(3), RadioConfig(pack_poses=False, setpoint_hz=50, pose_hz=50))[0]
    assert unpacked.poses == 150  # one pose packet per drone
    cfg = RadioConfig(setpoint_hz=50, pose_hz=50)
    (ld,) = check_budget(_fleet(3), cfg)
    # up: 150 setpoints + ceil(3/2)*50 = 100 poses + 30 pings + polls 3*(110 - 60) = 150
    assert (ld.setpoints, ld.poses, ld.pings, ld.polls) == (150, 100, 30, 150)
    assert ld.uplink == 430 and not ld.overloaded


def test_radios_are_independent_and_sims_unbudgeted():
    loads = radio_loads(_fleet(2, 0) + _fleet(2, 1) + [("s", "udp://127.0.0.1:19850")], RadioConfig())
    assert sorted(ld.radio for ld in loads) == ["radio://0", "radio://1"]
    assert radio_of("udp://127.0.0.1:19850") is None
    assert radio_of("udp://127.0.0.1:19850", budget_udp=True) == "udp://127.0.0.1"
    assert radio_of("radio://1/10/2M/E7E7E7E701") == "radio://1"


def _lab(text: str | None = None):
    """The lab config's drones and [radio] table, read as the station reads them."""
    import tomllib

    from groundstation.core import schema
    raw = tomllib.loads(text or (ROOT / "config" / "lab.toml").read_text())
    drones = [(d["name"], d["uri"]) for d in raw["drone"] if d.get("driver") == "crazyflie"]
    return drones, schema.load(RadioConfig, raw["radio"], "lab.toml", "radio"), raw


def test_lab_config_passes_and_an_overloaded_copy_is_refused():
    drones, radio, raw = _lab()
    assert len(drones) == 6 and raw["mocap"]["kind"] == "optitrack" and raw["mocap"]["host"]
    loads = check_budget(drones, radio, "lab.toml")
    assert [ld.uplink for ld in loads] == [430, 430] and [len(ld.drones) for ld in loads] == [3, 3]
    drones, radio, _ = _lab((ROOT / "config" / "lab.toml").read_text().replace("= 50.0", "= 100.0"))
    with pytest.raises(DriverConfigError, match=r"bad.toml: radio: radio radio://0 \(3 drones.*530 packets/s up"):
        check_budget(drones, radio, "bad.toml")


def test_packed_ids_must_differ_per_channel():
    from types import SimpleNamespace

    drones = [SimpleNamespace(name="a", uri="radio://0/80/2M/E7E7E7E705", driver="crazyflie"),
              SimpleNamespace(name="b", uri="radio://0/80/2M/F7E7E7E705", driver="crazyflie")]
    with pytest.raises(DriverConfigError, match="b and a both end in 05"):
        check_radio_budget(SimpleNamespace(drones=drones, radio=RadioConfig()), "x.toml")
    drones[1].uri = "radio://0/90/2M/F7E7E7E705"  # another channel: no clash
    assert len(check_radio_budget(SimpleNamespace(drones=drones, radio=RadioConfig()), "x.toml")) == 1


def test_radio_config_validation():
    from groundstation.core import schema
    with pytest.raises(ConfigError, match="radio.log_period_ms: must be within 10..2540"):
        schema.load(RadioConfig, {"log_period_ms": 5}, "x.toml", "radio")
    with pytest.raises(ConfigError, match="radio.sim_broadcast"):
        schema.load(RadioConfig, {"sim_broadcast": "127.0.0.1"}, "x.toml", "radio")
