"""Compile the numba kernels once before the test workers start (`make test` runs
`python -m tests.warm_caches`; as a script, tests/ would shadow packages such as `coverage`).

numba caches compiled kernels next to their sources; on a fresh clone every pytest-xdist
worker would otherwise compile the same kernels at the same time (tens of seconds of CPU
each). One short lockstep mission exercises the simulator, controller, planner, dispatch
and coverage kernels.
"""
from __future__ import annotations

import socket
import sys
import tempfile
import time

from groundstation.app.cli import main


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


if __name__ == "__main__":
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        rc = main(["demo", "config/demo.toml", "--events", "1", "--no-console", "--no-record",
                   "--recording-dir", tmp, "--listen", f"tcp/127.0.0.1:{free_port()}"])
    from groundstation.dispatch.sequential import warm

    warm()  # the sequential dispatch planner (not used by the demo's FCFS dispatch)
    print(f"numba caches warm in {time.monotonic() - t0:.0f} s (demo exit {rc})", file=sys.stderr)
    sys.exit(0)  # a failing mission is for the tests to report, not the warm-up
