"""The loop thread's scheduling priority: SCHED_FIFO while a wall-paced loop runs, if permitted."""
from __future__ import annotations

import logging
import os

import pytest

from groundstation.loop.priority import LoopPriority

linux = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="POSIX scheduling only")


@linux
def test_realtime_priority_applies_inside_and_is_restored(caplog):
    before = os.sched_getscheduler(0)
    with caplog.at_level(logging.WARNING), LoopPriority("realtime") as rt:
        inside = os.sched_getscheduler(0)
    assert os.sched_getscheduler(0) == before
    if rt:
        assert inside == os.SCHED_FIFO
    else:  # not permitted here: one warning naming the setting, normal priority
        assert inside == before
        assert 'station.priority = "realtime": not permitted' in caplog.text


@linux
def test_normal_priority_changes_nothing():
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    with LoopPriority("normal") as rt:
        assert not rt
        assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before


@linux
def test_lockstep_sim_never_runs_at_realtime_priority(tmp_path):
    from groundstation.app.config import load_config
    from groundstation.app.station import Station

    p = tmp_path / "rt.toml"
    p.write_text('[station]\npriority = "realtime"\n[arena]\nsize = [3.0, 3.0]\nresolution = 0.1\n[[drone]]\nname = "cf1"\nstart = [1.0, 1.0, 0.0]\n')
    st = Station(load_config(p), "rt", bus=False, record=False)  # lockstep: runs flat out
    seen = []
    try:
        st.start()
        st.fleet.listeners.append(lambda fl: seen.append(os.sched_getscheduler(0)))
        st.run(lambda fl: fl.tick_count > 5)
    finally:
        st.shutdown()
    assert seen and all(s != os.SCHED_FIFO for s in seen)


def test_priority_setting_is_validated(tmp_path, capsys):
    from groundstation.app.cli import main

    p = tmp_path / "bad.toml"
    p.write_text('[station]\npriority = "high"\n[arena]\nsize = [3.0, 3.0]\nresolution = 0.1\n[[drone]]\nname = "cf1"\nstart = [1.0, 1.0, 0.0]\n')
    assert main(["check", str(p)]) == 2
    assert "station.priority: must be one of 'normal', 'realtime', got 'high'" in capsys.readouterr().err


@linux
def test_share_drops_to_normal_and_compute_raises_again():
    before = os.sched_getscheduler(0)
    with LoopPriority("realtime") as p:
        if not p:
            pytest.skip("real-time priority not permitted here")
        assert os.sched_getscheduler(0) == os.SCHED_FIFO
        p.share()  # the tick's messages go to the bus at normal priority
        assert os.sched_getscheduler(0) == before
        p.compute()
        assert os.sched_getscheduler(0) == os.SCHED_FIFO
        p.share()
    assert os.sched_getscheduler(0) == before
    p.compute()  # outside the loop: no effect
    assert os.sched_getscheduler(0) == before


@linux
def test_a_paced_loop_at_normal_priority_runs_with_a_slice_of_one_period():
    from groundstation.loop.priority import thread_slice

    before = thread_slice()
    if before is None:
        pytest.skip("this kernel has no per-thread time slices (sched_getattr)")
    with LoopPriority("normal", 0.01) as p:
        if not p.slice_set:
            pytest.skip("this kernel has no custom time slices (Linux >= 6.12)")
        assert thread_slice() == 10_000_000
        assert os.sched_getscheduler(0) == os.SCHED_OTHER and not p
    assert thread_slice() == before and not p.slice_set
    with LoopPriority("normal") as p:  # lockstep (no period): the slice is left alone
        assert thread_slice() == before and not p.slice_set


def test_slice_asked_for_is_clamped_to_the_kernels_bounds():
    from groundstation.loop.priority import SLICE_MAX, set_thread_slice, thread_slice

    before = thread_slice()
    if before is None or not set_thread_slice(10 * SLICE_MAX):
        pytest.skip("this kernel has no custom time slices")
    try:
        assert thread_slice() == SLICE_MAX
    finally:
        set_thread_slice(before)
