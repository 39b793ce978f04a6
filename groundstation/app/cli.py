"""`groundstation` command line: one module per subcommand in `groundstation.app.commands`.

Each command module defines `NAME`, `HELP`, `add_arguments(parser)` and `run(args) -> int`.
Bad input anywhere raises `UserError`, which is printed as one line with exit status 2.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys
from typing import NoReturn

from drivers.base import DriverError
from groundstation.app import commands
from groundstation.core.errors import UserError
from sim.errors import SimError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2, like every other bad input
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="groundstation", description="Flight-operations ground station for Crazyflie swarms.")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output on stderr")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda i: i.name):
        mod = importlib.import_module(f"{commands.__name__}.{info.name}")
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose + 1, 2),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    if not getattr(args, "_run", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args._run(args) or 0)
    except (UserError, DriverError, SimError) as exc:
        print(f"groundstation {args.command}: error: {one_line(exc)}", file=sys.stderr)
        if argv is None:  # a process of its own (not a test calling main): it may end here
            exit_past_native_threads(2)
        return 2
    except KeyboardInterrupt:
        print(f"groundstation {args.command}: interrupted", file=sys.stderr)
        return 130


NATIVE_THREADS = ("mocap-",)  # threads that may sit inside a C++ library (motioncapture) when we give up


def one_line(exc: BaseException) -> str:
    """An error for the terminal: its first line (library messages can carry whole tracebacks)."""
    text = str(exc).strip()
    return (text.splitlines() or [type(exc).__name__])[0]


def exit_past_native_threads(code: int) -> None:
    """Leave at once (no interpreter shutdown) when a thread still sits in native mocap code: tearing
    the library's objects down under it aborts the process ("terminate called without an active
    exception", SIGABRT) instead of exiting with `code`. Returns when no such thread is alive."""
    import threading
    from os import _exit as exit_now  # the one exit that skips the interpreter's shutdown

    if any(t.is_alive() and t.name.startswith(NATIVE_THREADS) for t in threading.enumerate()):
        sys.stdout.flush()
        sys.stderr.flush()
        logging.shutdown()
        exit_now(code)


if __name__ == "__main__":
    sys.exit(main())
