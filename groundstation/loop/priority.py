"""Scheduling priority of the fleet loop thread (the only OS-specific knob of the loop).

On a small machine the loop shares the cores with Zenoh's threads, the recorder and any
local subscriber; a time slice lost to one of them (~4 ms on Linux) is a missed 100 Hz
deadline. `priority = "realtime"` in `[station]` runs the loop thread under SCHED_FIFO
while it is paced to the wall clock (as flight software runs its control loop), and back
to normal afterwards; threads started earlier keep normal priority. Each tick computes at
real-time priority and drops to normal just before it hands its messages to Zenoh
(`share`): Zenoh's sending thread, woken on the loop's core, would otherwise wait for the
loop to sleep (measured: subscriber latency p99 2.3 ms without the drop, 1.8 ms with it).
It needs the right to (CAP_SYS_NICE, or an `rtprio` limit in /etc/security/limits.conf);
without it the loop runs at normal priority and says so once. Linux's real-time
throttling (95 % of each second by default) keeps a runaway loop from freezing the machine.
"""
from __future__ import annotations

import logging
import os

log = logging.getLogger(__name__)

FIFO_PRIORITY = 10  # of 1..99: above every normal thread, below the kernel's own real-time threads


class LoopPriority:
    """`with LoopPriority(kind) as p:` the calling thread's priority while a loop runs; `bool(p)` is
    whether real-time priority was granted; `compute()` / `share()` switch it within a tick."""

    def __init__(self, kind: str = "normal") -> None:
        self.kind = kind
        self.granted = False
        self.active = False  # inside the `with` block, granted
        self._high = False
        self._before: tuple[int, os.sched_param] | None = None

    def __bool__(self) -> bool:
        return self.granted

    def __enter__(self) -> "LoopPriority":
        if self.kind != "realtime" or not hasattr(os, "sched_setscheduler"):
            return self
        try:
            self._before = os.sched_getscheduler(0), os.sched_getparam(0)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
        except (PermissionError, OSError) as exc:
            log.warning("station.priority = \"realtime\": not permitted (%s); the loop runs at normal priority "
                        "(grant CAP_SYS_NICE or an rtprio limit, see README)", exc.strerror or exc)
            return self
        self.granted = self.active = self._high = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self.active and self._high and self._before is not None:
            os.sched_setscheduler(0, self._before[0], self._before[1])
        self.active = self._high = False

    def compute(self) -> None:
        """Real-time priority for the tick's work (no-op unless active)."""
        if self.active and not self._high:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
            self._high = True

    def share(self) -> None:
        """Normal priority while the tick's messages go to the bus and the loop sleeps."""
        if self.active and self._high and self._before is not None:
            os.sched_setscheduler(0, self._before[0], self._before[1])
            self._high = False


def background_process() -> None:
    """Make the calling process a background worker of the loop (the telemetry and decision
    processes): SCHED_BATCH, so waking it (the loop's pipe write) never preempts the loop on its
    core; it still gets its full share of the CPU. Measured: a 2 KB pipe write that woke the
    telemetry process cost the loop ~0.9 ms (the worker ran first) under SCHED_OTHER."""
    if hasattr(os, "sched_setscheduler") and hasattr(os, "SCHED_BATCH"):
        try:
            os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
        except OSError as exc:  # not permitted in some containers: normal scheduling
            log.info("background process keeps normal scheduling (%s)", exc)
