"""The loop's phase lock to mocap frames (loop/phase.py): pure arithmetic on station times."""
from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.loop.phase import LEAD, LEAD_MAX, LEAD_MIN, MAX_STEP, PhaseLock, lockable

DT = 0.01


def fly(period: float, offset: float, ticks: int = 300, jitter: float = 0.0, drop: float = 0.0, seed: int = 0,
        **lock_args):
    """A loop at 100 Hz reading frames that arrive every `period` s from `offset`: each tick
    starts at t, reads the newest frame arrived by then, and moves the next tick by the shift.
    Returns the wait (tick start - newest arrival) of every tick and the shifts."""
    rng = np.random.default_rng(seed)
    arrivals = offset + period * np.arange(int(ticks * DT / period) + 10)
    arrivals = arrivals + rng.uniform(-jitter, jitter, len(arrivals))
    kept = rng.random(len(arrivals)) >= drop
    lock, t, waits, shifts = PhaseLock(DT, **lock_args), 0.0, [], []
    for _ in range(ticks):
        seen = arrivals[(arrivals <= t) & kept]
        newest = float(seen.max()) if len(seen) else -math.inf
        s = lock.shift(t, newest)
        waits.append(t - newest)
        shifts.append(s)
        t += DT + s
    return np.array(waits), np.array(shifts), lock


@pytest.mark.parametrize("offset", [0.0001, 0.003, 0.005, 0.0095])
def test_frames_at_the_loops_rate_are_used_lead_after_they_arrive(offset):
    waits, shifts, lock = fly(0.01, offset)
    assert lock.locked
    assert waits[:20].max() > 0.002 or offset < 0.002 or offset > 0.008  # the grid's wait before locking
    np.testing.assert_allclose(waits[-100:], LEAD_MIN, atol=2e-5)  # then each frame is picked up LEAD_MIN after it
    assert lock.lead == pytest.approx(LEAD_MIN)  # came: frames on a perfect clock need no more
    assert np.abs(shifts).max() <= MAX_STEP * DT + 1e-12  # never more than 1 ms a tick
    assert np.abs(shifts[-100:]).max() < 1e-5  # and once locked, the grid again


@pytest.mark.parametrize("period", [0.005, 0.0025, 0.02])
def test_frames_at_a_multiple_or_fraction_of_the_rate_lock_too(period):
    waits, _, lock = fly(period, 0.0042)
    assert lock.locked
    fresh = waits[-100:] if period <= DT else waits[-100:][waits[-100:] < DT]  # (at 50 Hz every other tick)
    np.testing.assert_allclose(fresh, LEAD_MIN, atol=2e-5)


def test_a_fixed_lead_is_kept():
    waits, _, lock = fly(0.01, 0.003, adaptive=False)
    np.testing.assert_allclose(waits[-100:], LEAD, atol=2e-5)
    assert lock.lead == LEAD


def late_reads(waits: np.ndarray) -> float:
    """Share of ticks that read a frame more than half a period old: the frame of their period
    came after they started (it is read a tick late)."""
    return float(np.mean(waits > DT / 2))


@pytest.mark.parametrize("jitter", [0.0002, 0.0004])
def test_the_lead_grows_with_the_frames_jitter_so_no_frame_is_read_a_tick_late(jitter):
    waits, _, lock = fly(0.01, 0.006, ticks=1000, jitter=jitter, seed=2)
    assert 1.5 * jitter < lock.lead - LEAD_MIN <= 2 * jitter + 1e-9  # a gap is off by up to twice the jitter
    assert late_reads(waits[-800:]) < 0.005
    fixed, _, _ = fly(0.01, 0.006, ticks=1000, jitter=jitter, seed=2, lead=LEAD_MIN, adaptive=False)
    assert late_reads(fixed[-800:]) > 0.05  # the simulator's lead on this feed: many frames a tick late


def test_the_lead_is_bounded_on_a_very_irregular_feed():
    _, _, lock = fly(0.01, 0.006, ticks=600, jitter=0.003, seed=3)
    assert lock.lead <= LEAD_MAX


def test_frames_at_an_unrelated_rate_leave_the_grid_alone():
    waits, shifts, lock = fly(1 / 120, 0.003)
    assert not lock.locked and not shifts.any()


def test_jittered_and_dropped_frames_still_lock_and_the_shift_stays_bounded():
    waits, shifts, lock = fly(0.01, 0.006, ticks=600, jitter=0.0005, drop=0.1, seed=4)
    assert lock.locked and np.abs(shifts).max() <= MAX_STEP * DT + 1e-12
    fresh = waits[-300:][waits[-300:] < DT / 2]
    assert np.percentile(fresh, 99) < 0.0025  # vs up to 10 ms on the grid


def test_no_frames_no_shift():
    lock = PhaseLock(DT)
    assert [lock.shift(k * DT, -math.inf) for k in range(20)] == [0.0] * 20 and not lock.locked


def test_lockable_ratios():
    assert lockable(0.01, 0.01) and lockable(0.005, 0.01) and lockable(0.02, 0.01) and lockable(0.0101, 0.01)
    assert not lockable(1 / 120, 0.01) and not lockable(0.015, 0.01) and not lockable(0.0, 0.01)
