"""Reliability soak: 10 simulated drones, 10,000 events, random faults all the way through.

Target (issue 8): every event served or explicitly failed with a reason, zero collisions,
memory growth under 10 %; here also every fault that needs a reaction gets one and no
airborne drone is ever without commands. Baseline, side by side: the same soak (500
events) with the failsafes off (only the fleet's own link-loss and onboard-fault handling).
"""
from __future__ import annotations

import os

import pytest

from groundstation.app.commands.soak import SoakConfig, run_soak

EVENTS = int(os.environ.get("SOAK_EVENTS", "10000"))


@pytest.mark.benchmark
@pytest.mark.timeout(7200)
def test_soak_10_drones_10000_events():
    r = run_soak(SoakConfig(drones=10, events=EVENTS))
    print("\n--- failsafes on ---\n" + r.summary(), flush=True)
    base = run_soak(SoakConfig(drones=10, events=max(100, EVENTS // 20), failsafes=False))
    print("\n--- baseline: failsafes off ---\n" + base.summary(), flush=True)
    assert r.pending == 0 and r.served + sum(r.failed.values()) == r.events
    assert all(reason for reason in r.failed)
    assert r.collisions == 0
    assert r.memory_growth < 0.10
    assert r.handled == r.needing_reaction, r.unhandled
    assert r.uncommanded_ticks == 0
    assert r.served >= 0.95 * r.events
    assert r.idle_wait_max <= 1.0, r.summary()  # never an event waiting while enough healthy free UAVs idle
    assert base.handled < base.needing_reaction  # without failsafes, faults go unanswered
