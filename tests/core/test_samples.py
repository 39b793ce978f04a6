"""The loop's per-tick figures: a ring of the last values, oldest dropped first, p99 over the last minute."""
from __future__ import annotations

import numpy as np
import pytest

from groundstation.loop.fleet import TickStats
from groundstation.loop.samples import WINDOW, Samples


def test_keeps_the_newest_values_in_time_order():
    s = Samples(5)
    assert len(s) == 0 and s.last().size == 0 and np.isnan(s.percentile(99))
    for v in range(3):
        s.append(v)
    assert np.array(s).tolist() == [0, 1, 2]
    for v in range(3, 12):
        s.append(v)
    assert len(s) == 5 and np.array(s).tolist() == [7, 8, 9, 10, 11]
    assert s.last(2).tolist() == [10, 11] and s.last(99).tolist() == [7, 8, 9, 10, 11]
    s.clear()
    assert len(s) == 0
    s.append(4.0)
    assert np.array(s, dtype=np.float32).dtype == np.float32 and s.last().tolist() == [4.0]


def test_wrapping_matches_a_plain_list():
    rng = np.random.default_rng(3)
    s, ref = Samples(97), []
    for v in rng.random(1000):
        s.append(v)
        ref.append(v)
        k = int(rng.integers(0, 120))
        assert np.array_equal(s.last(k), np.array(ref[-97:][-k:] if k else []))


def test_tick_p99_is_the_last_minute_of_a_longer_record():
    stats = TickStats(durations=Samples(5 * WINDOW))  # a benchmark keeps every tick
    for _ in range(4 * WINDOW):
        stats.durations.append(0.050)  # an old bad stretch
    for _ in range(WINDOW):
        stats.durations.append(0.001)
    assert stats.p99_ms() == pytest.approx(1.0)
    assert len(np.array(stats.durations)) == 5 * WINDOW


def test_capacity_must_be_positive():
    with pytest.raises(ValueError, match="capacity"):
        Samples(0)
