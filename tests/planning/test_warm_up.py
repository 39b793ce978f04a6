"""A started station has its planner's compiled kernels loaded: the first path a failsafe or an
operator asks for in flight is as fast as any later one (a cold first plan took ~85 ms, eight
missed 100 Hz deadlines, when the first battery-low return of a mission was planned in the loop)."""
from __future__ import annotations

import pytest

from tests.conftest import fresh_probe

PROBE = """
import json, sys, time
import numpy as np
from groundstation.app.config import load_config
from groundstation.app.station import Station
st = Station(load_config(sys.argv[1]), "warm", bus=False, record=False, realtime=False)
st.start()
times = []
for k in range(3):
    t0 = time.perf_counter()
    st.fleet.planner(np.array([1.0, 1.0 + k, 1.0]), np.array([6.5, 6.0 - k, 1.0]))
    times.append((time.perf_counter() - t0) * 1e3)
st.shutdown()
print(json.dumps(times))
"""


@pytest.mark.timeout(300)
def test_first_plan_after_start_is_warm(tmp_path):
    cfg = tmp_path / "warm.toml"
    cfg.write_text('[station]\nclock = "lockstep"\n[arena]\nsize = [8.0, 8.0]\nresolution = 0.1\n'
                   '[[arena.obstacles]]\nmin = [3.0, 3.0]\nmax = [4.0, 5.0]\n[recording]\nenabled = false\n'
                   '[[drone]]\nname = "cf1"\nstart = [1.0, 1.0, 0.0]\n')
    first, *later = fresh_probe(PROBE, str(cfg))
    assert first < max(20.0, 5 * max(later)), (first, later)
