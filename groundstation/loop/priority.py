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

At normal priority (the default, no rights needed) the paced loop thread asks for a time
slice of one loop period (`slice_s`, Linux >= 6.12 EEVDF custom slices, `sched_setattr`'s
`sched_runtime`): the default slice (0.7 ms x (1 + log2 cores), 1.4 ms on 2 cores) is shorter
than a busy tick, and a thread past its slice is preempted by the next task woken on its core
(the telemetry process woken by the tick's snapshot, a CPU hog), measured as 2-10 ms stalls in
10 % of the ticks of a 10-drone mission beside a busy core (tick p99 5.5 -> 3.1 ms). The slice
changes when the loop may be preempted, not its share of the CPU. Elsewhere it is a no-op.
"""
from __future__ import annotations

import ctypes
import logging
import os
import platform

log = logging.getLogger(__name__)

FIFO_PRIORITY = 10  # of 1..99: above every normal thread, below the kernel's own real-time threads


class _SchedAttr(ctypes.Structure):
    _fields_ = [("size", ctypes.c_uint32), ("sched_policy", ctypes.c_uint32), ("sched_flags", ctypes.c_uint64),
                ("sched_nice", ctypes.c_int32), ("sched_priority", ctypes.c_uint32), ("sched_runtime", ctypes.c_uint64),
                ("sched_deadline", ctypes.c_uint64), ("sched_period", ctypes.c_uint64),
                ("sched_util_min", ctypes.c_uint32), ("sched_util_max", ctypes.c_uint32)]


_SYSCALLS = {"x86_64": (314, 315), "aarch64": (274, 275)}  # sched_setattr, sched_getattr
SLICE_MIN, SLICE_MAX = 100_000, 100_000_000  # ns: the kernel's bounds on a custom slice


def _syscall(which: int, *args) -> bool:
    """sched_setattr (0) or sched_getattr (1) on the calling thread; False where Linux lacks it."""
    nums = _SYSCALLS.get(platform.machine()) if platform.system() == "Linux" else None
    return nums is not None and ctypes.CDLL(None, use_errno=True).syscall(nums[which], 0, *args) == 0


def thread_slice() -> int | None:
    """The calling thread's fair-scheduler time slice (ns), or None where it cannot be read."""
    a = _SchedAttr()
    if not _syscall(1, ctypes.byref(a), ctypes.sizeof(a), 0):
        return None
    return int(a.sched_runtime) if a.sched_policy in (os.SCHED_OTHER, os.SCHED_BATCH) else None


def set_thread_slice(ns: int) -> bool:
    """Ask for a fair-scheduler slice of `ns` for the calling thread (policy and nice kept; 0: the
    kernel's default again); False where the kernel has no custom slices or refuses."""
    if thread_slice() is None:
        return False
    runtime = 0 if ns == 0 else int(min(max(ns, SLICE_MIN), SLICE_MAX))
    a = _SchedAttr(size=ctypes.sizeof(_SchedAttr), sched_policy=os.sched_getscheduler(0),
                   sched_nice=os.getpriority(os.PRIO_PROCESS, 0), sched_runtime=runtime)
    return _syscall(0, ctypes.byref(a), 0) and (runtime == 0 or thread_slice() == runtime)


class LoopPriority:
    """`with LoopPriority(kind) as p:` the calling thread's priority while a loop runs; `bool(p)` is
    whether real-time priority was granted; `compute()` / `share()` switch it within a tick."""

    def __init__(self, kind: str = "normal", slice_s: float | None = None) -> None:
        self.kind = kind
        self.slice_s = slice_s  # the loop period: the time slice asked for at normal priority
        self._slice_set = False  # the thread runs with its own slice (inside the `with` block)
        self.granted = False
        self.active = False  # inside the `with` block, granted
        self._high = False
        self._before: tuple[int, os.sched_param] | None = None

    def __bool__(self) -> bool:
        return self.granted

    def __enter__(self) -> "LoopPriority":
        self._enter_realtime()
        if self.slice_s is not None and not self.granted:  # (SCHED_FIFO has no slice)
            self._slice_set = set_thread_slice(int(self.slice_s * 1e9))
        return self

    def _enter_realtime(self) -> None:
        if self.kind != "realtime" or not hasattr(os, "sched_setscheduler"):
            return
        try:
            self._before = os.sched_getscheduler(0), os.sched_getparam(0)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
        except (PermissionError, OSError) as exc:
            log.warning("station.priority = \"realtime\": not permitted (%s); the loop runs at normal priority "
                        "(grant CAP_SYS_NICE or an rtprio limit, see README)", exc.strerror or exc)
            return
        self.granted = self.active = self._high = True

    def __exit__(self, *exc: object) -> None:
        if self.active and self._high and self._before is not None:
            os.sched_setscheduler(0, self._before[0], self._before[1])
        self.active = self._high = False
        if self._slice_set:
            set_thread_slice(0)  # the kernel's default slice again
            self._slice_set = False

    @property
    def slice_set(self) -> bool:
        """Whether the loop thread runs with its own time slice (inside the `with` block)."""
        return self._slice_set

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


def background_process(nice: int = 0) -> None:
    """Make the calling process a background worker of the loop (the telemetry and decision
    processes): SCHED_BATCH, so waking it (the loop's pipe write) never preempts the loop on its
    core; it still gets its full share of the CPU. Measured: a 2 KB pipe write that woke the
    telemetry process cost the loop ~0.9 ms (the worker ran first) under SCHED_OTHER."""
    if hasattr(os, "sched_setscheduler") and hasattr(os, "SCHED_BATCH"):
        try:
            os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
        except OSError as exc:  # not permitted in some containers: normal scheduling
            log.info("background process keeps normal scheduling (%s)", exc)
    if nice > 0:  # a smaller share when it competes with the loop for a core (never refused: lowering oneself)
        os.nice(nice)
