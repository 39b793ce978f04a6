"""The VM's stolen CPU time beside a paced run's missed deadlines, second by second.

On a virtual machine the host may not run a vCPU for milliseconds (/proc/stat's *steal*): a tick
it falls in misses its deadline whatever the loop does. Benchmarks add `PerSecond` to the fleet's
listeners and print its summary, so a miss can be told from the station's own.
"""
from __future__ import annotations

import os

import numpy as np


def steal_ms() -> float:
    """CPU time the hypervisor took from this VM's vCPUs so far (ms, all CPUs; 0 off Linux)."""
    try:
        with open("/proc/stat") as f:
            return int(f.readline().split()[8]) * 1e3 / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


class PerSecond:
    """Fleet listener: once a second, the missed deadlines and the VM's stolen time so far."""

    def __init__(self) -> None:
        self.rows: list[tuple[int, float]] = []

    def __call__(self, fleet) -> None:
        if not self.rows or fleet.tick_count % 100 == 0:  # from the first tick, then once a second
            self.rows.append((fleet.clock.missed, steal_ms()))

    def summary(self) -> str:
        a = np.array(self.rows, dtype=float).reshape(-1, 2)
        if len(a) < 2:
            return "no per-second figures"
        missed, steal = np.diff(a[:, 0]), np.diff(a[:, 1])
        bad = missed > 0
        return (f"stolen by the hypervisor {steal.sum():.0f} ms of CPU in {len(steal)} s (in {int((steal > 0).sum())} of "
                f"the seconds); seconds with a missed "
                f"deadline {int(bad.sum())} (with steal in them: {int((bad & (steal > 0)).sum())}); "
                f"misses in seconds with steal {int(missed[steal > 0].sum())} of {int(missed.sum())}; "
                f"seconds (from the start) with misses {np.flatnonzero(bad)[:20].tolist()}")
