"""Scheduling priority of the fleet loop thread (the only OS-specific knob of the loop).

On a small machine the loop shares the cores with Zenoh's threads, the recorder and any
local subscriber; a time slice lost to one of them (~4 ms on Linux) is a missed 100 Hz
deadline. `priority = "realtime"` in `[station]` runs the loop thread under SCHED_FIFO
while it is paced to the wall clock (as flight software runs its control loop), and back
to normal afterwards; threads started earlier keep normal priority. It needs the right to
(CAP_SYS_NICE, or an `rtprio` limit in /etc/security/limits.conf); without it the loop
runs at normal priority and says so once. Linux's real-time throttling (95 % of each
second by default) keeps a runaway loop from freezing the machine.
"""
from __future__ import annotations

import logging
import os
from contextlib import contextmanager
from typing import Iterator

log = logging.getLogger(__name__)

FIFO_PRIORITY = 10  # of 1..99: above every normal thread, below the kernel's own real-time threads


@contextmanager
def loop_priority(kind: str) -> Iterator[bool]:
    """While the block runs, the calling thread has `kind` priority ("normal" or "realtime");
    yields whether real-time priority is in effect."""
    if kind != "realtime" or not hasattr(os, "sched_setscheduler"):
        yield False
        return
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
    except (PermissionError, OSError) as exc:
        log.warning("station.priority = \"realtime\": not permitted (%s); the loop runs at normal priority "
                    "(grant CAP_SYS_NICE or an rtprio limit, see README)", exc.strerror or exc)
        yield False
        return
    try:
        yield True
    finally:
        os.sched_setscheduler(0, before[0], before[1])
