"""A started station has the simulator's compiled kernels loaded: the first physics step of a
paced run loaded them from numba's cache in one tick (~25 ms at 100 drones: 3 missed deadlines
at the start of every run), and the types the loop then passes add no new compilation."""
from __future__ import annotations

import pytest

from tests.conftest import fresh_probe

PROBE = """
import json, sys
from groundstation.app.config import load_config
from groundstation.app.station import Station
from groundstation.loop.statemachine import State
from sim import kernel
from sim.firmware import inbox_flush
st = Station(load_config(sys.argv[1]), "warm", bus=False, record=False, realtime=False)
st.start()
after_start = [len(kernel.run.signatures), len(inbox_flush.signatures)]
for i in range(len(st.fleet.names)):
    st.fleet.takeoff(i)
st.run(lambda fl: all(s == State.HOVERING for s in fl.states), max_time=20)
after_flight = [len(kernel.run.signatures), len(inbox_flush.signatures)]
st.shutdown()
print(json.dumps([after_start, after_flight]))
"""


@pytest.mark.timeout(300)
def test_simulator_kernels_loaded_at_start_and_not_again(tmp_path):
    cfg = tmp_path / "warm.toml"
    cfg.write_text('[station]\nclock = "lockstep"\n[arena]\nsize = [4.0, 4.0]\nresolution = 0.1\n'
                   '[recording]\nenabled = false\n'
                   '[[drone]]\nname = "cf1"\nstart = [1.0, 1.0, 0.0]\n[[drone]]\nname = "cf2"\nstart = [2.5, 2.5, 0.0]\n')
    after_start, after_flight = fresh_probe(PROBE, str(cfg))
    assert after_start == [1, 1]  # loaded by start, before any tick stepped the physics
    assert after_flight == after_start  # the loop's own calls needed nothing more
