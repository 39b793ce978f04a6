"""ControlConfig / DroneGains loading through groundstation.core.schema."""
import pytest

from groundstation.control.config import ControlConfig, DroneGains, load_control_config, load_drone_gains
from groundstation.core.errors import ConfigError


def test_defaults_and_nested_tables():
    cfg = load_control_config({"mode": "position", "profile": {"v_max": 0.5}, "estimator": {"meas_std": 0.002}},
                              "station.toml")
    assert cfg.mode == "position" and cfg.profile.v_max == 0.5 and cfg.estimator.meas_std == 0.002
    assert cfg.total_mass == pytest.approx(0.032)


@pytest.mark.parametrize("data, field", [
    ({"mode": "fast"}, "control.mode"),
    ({"path_method": "wiggle"}, "control.path_method"),
    ({"max_tilt": 1.2}, "control.max_tilt"),
    ({"profile": {"v_min": 0.9, "v_max": 0.5}}, "control.profile.v_min"),
    ({"gain": 1.0}, "control.gain"),
    ({"pos_kp_xy": -1.0}, "control.pos_kp_xy"),
])
def test_bad_values_name_the_field(data, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_control_config(data, "station.toml")


def test_drone_gains_override_resolution():
    cfg = ControlConfig(vel_kp_xy=5.0)
    g = load_drone_gains({"vel_kp_xy": 7.5, "mass": 0.035}, "station.toml", "drone[1].gains")
    r = cfg.resolve(g)
    assert r.vel_kp_xy == 7.5 and r.mass == 0.035 and r.pos_kp_xy == cfg.pos_kp_xy
    assert cfg.resolve(None).vel_kp_xy == 5.0 and cfg.resolve(DroneGains()).mass == pytest.approx(0.032)
    with pytest.raises(ConfigError, match=r"drone\[1\]\.gains\.mass"):
        load_drone_gains({"mass": 2.0}, "station.toml", "drone[1].gains")


def test_thrust_max_is_the_thrust_curve_at_the_pwm_cap():
    from drivers.units import PWM_MAX, pwm_to_thrust
    from groundstation.control.config import THRUST_MAX

    assert THRUST_MAX == pytest.approx(float(pwm_to_thrust(PWM_MAX)), rel=1e-9)
