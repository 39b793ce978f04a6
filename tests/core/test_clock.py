"""The injected clocks: pacing, missed deadlines, and an emergency stop waking the wait."""
import threading
import time

from groundstation.loop.clock import SimClock, WallClock


def test_a_set_wake_event_ends_the_wait_early_and_time_does_not_move_on():
    for clock in (SimClock(realtime=True), WallClock()):
        wake = threading.Event()
        t0 = clock.now()
        threading.Timer(0.02, wake.set).start()
        w0 = time.monotonic()
        assert clock.sleep_until(t0 + 1.0, wake) is True
        assert time.monotonic() - w0 < 0.5
        assert clock.now() < t0 + 1.0
        wake.clear()
        clock.resync()  # the loop's pacing anchor: now
        assert clock.sleep_until(clock.now() + 0.01, wake) is False  # nothing woke it: the deadline came
        assert clock.missed == 0


def test_a_lockstep_clock_never_waits_and_advances_its_listeners():
    clock = SimClock()
    seen = []
    clock.add_listener(seen.append)
    wake = threading.Event()
    wake.set()
    assert clock.sleep_until(0.5, wake) is False  # lockstep: nothing to wait for, time moves on
    assert clock.now() == 0.5 and seen == [0.5]
    assert clock.sleep_until(0.2) is False and clock.now() == 0.5  # never backwards


def test_a_late_call_counts_a_missed_deadline():
    clock = WallClock()
    assert clock.sleep_until(clock.now() - 0.1) is False
    assert clock.missed == 1
