"""The fault schedule answers as a scan of every fault ever added, while scanning only live ones."""
from __future__ import annotations

import numpy as np

from sim.config import FaultSpec
from sim.faults import FaultSchedule, ScheduledFault

KINDS = ("mocap_dropout", "packet_loss", "link_loss", "battery_drop", "gust", "motor_failure")


def brute(faults: list[ScheduledFault], n: int, step: int):
    """The answers from every fault (what the schedule did before it kept a live list)."""
    active = [f for f in faults if f.start <= step < f.end]
    bound = min((b for f in faults for b in (f.start, f.end) if step < b), default=2**62)
    mags = {}
    for kind in KINDS:
        out = np.zeros(n)
        for f in active:
            if f.spec.kind == kind:
                out[f.index] = max(out[f.index], f.spec.magnitude)
        mags[kind] = out
    return active, bound, mags


def test_live_faults_answer_as_all_faults_and_past_ones_are_dropped():
    rng = np.random.default_rng(3)
    n, rate, grace = 4, 100, 500
    sched = FaultSchedule(n, grace=grace)
    step = 0
    for _ in range(3000):
        step += int(rng.integers(1, 40))
        if rng.random() < 0.5:  # a fault from now, 0.1..8 s long
            kind = str(rng.choice(KINDS))
            start = step + int(rng.integers(0, 50))
            spec = FaultSpec(kind, f"cf{rng.integers(n)}", start / rate, float(rng.uniform(0.1, 8.0)),
                             float(rng.uniform(0.1, 1.0)), direction=(1.0, 0.0, 0.0), motor=1)
            sched.add(ScheduledFault(spec, int(rng.integers(n)), start, start + int(rng.integers(10, 800))))
        ask = step - int(rng.integers(0, 200)) if rng.random() < 0.3 else step  # the mocap asks about older frames
        active, bound, mags = brute(sched.faults, n, ask)
        assert sched.active(ask) == active
        assert sched.next_boundary(ask) == bound
        for kind in KINDS:
            assert np.array_equal(sched.magnitudes(kind, ask), mags[kind])
        assert all(sched.has_kind(k) == any(f.spec.kind == k for f in sched.faults) for k in KINDS)
    assert len(sched.faults) > 1000
    # faults over for longer than the grace are no longer scanned: a long run's history costs nothing per step
    assert len(sched.live) < 60
    assert all(f.end > step - 2 * grace for f in sched.live)
