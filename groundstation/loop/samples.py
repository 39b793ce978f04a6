"""A per-tick figure's last values in a preallocated array (tick durations, mocap-to-setpoint).

`append` stores a float without keeping a Python object per value; `last(n)` gives the newest
`n` in time order. A deque of floats cost the loop thread 3-6 ms once a second at 30,000 values
(every value converted for the station's p99), and its floats fed the garbage collector.
"""
from __future__ import annotations

import numpy as np

WINDOW = 6000  # the values a figure like the tick p99 is taken over: one minute at 100 Hz


class Samples:
    """The last `capacity` values appended (oldest dropped first)."""

    def __init__(self, capacity: int = WINDOW) -> None:
        if capacity < 1:
            raise ValueError(f"a sample buffer needs a capacity >= 1, got {capacity}")
        self._a = np.zeros(int(capacity))
        self._n = 0  # values appended since the last clear

    @property
    def capacity(self) -> int:
        return len(self._a)

    def append(self, value: float) -> None:
        self._a[self._n % len(self._a)] = value
        self._n += 1

    def clear(self) -> None:
        self._n = 0

    def __len__(self) -> int:
        return min(self._n, len(self._a))

    def last(self, n: int | None = None) -> np.ndarray:
        """A copy of the newest `n` values (all kept, if None or more), oldest first."""
        k = len(self) if n is None else max(0, min(int(n), len(self)))
        end = self._n % len(self._a)
        if k <= end:
            return self._a[end - k:end].copy()
        return np.concatenate((self._a[len(self._a) - (k - end):], self._a[:end]))

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        a = self.last()
        return a if dtype is None else a.astype(dtype)

    def percentile(self, q: float, window: int = WINDOW) -> float:
        """The q-th percentile of the newest `window` values (nan when empty)."""
        v = self.last(window)
        return float(np.percentile(v, q)) if len(v) else float("nan")
