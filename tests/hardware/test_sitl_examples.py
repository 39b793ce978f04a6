"""What cflib's official example scripts need of the simulated Crazyflie, through cflib's public
API (each test is a fix found by `tests/benchmarks/run_cflib_examples.py`). Real time, loopback."""
from __future__ import annotations

import numpy as np
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

from drivers.crazyflie import init_cflib
from sim.crtp.sitl import Sitl
from tests.hardware.test_sitl_firmware import _wait

pytestmark = pytest.mark.timeout(60)


def test_led_bitmask_parameter_is_in_the_table_and_settable(tmp_path):
    """`sbs_swarm.py`'s light check: `led.bitmask` (src/drivers/src/led.c) on a deckless drone."""
    init_cflib()
    with Sitl(["cf1"], np.array([[0.5, 0.5, 0.0]]), broadcast_port=None, seed=1) as sitl:
        with SyncCrazyflie(sitl.uris[0], cf=Crazyflie(rw_cache=str(tmp_path))) as scf:
            param = scf.cf.param
            assert "bitmask" in param.toc.toc["led"]
            assert int(param.get_value("led.bitmask")) == 0
            param.set_value("led.bitmask", 255)
            assert _wait(lambda: int(param.get_value("led.bitmask")) == 255, 2.0)
            assert sitl.server.firmware[0].param("led.bitmask") == 255
            param.set_value("led.bitmask", 0)
            assert _wait(lambda: int(param.get_value("led.bitmask")) == 0, 2.0)
