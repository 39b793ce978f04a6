"""argparse value types shared by the subcommands: bad values give argparse's one-line error
(`groundstation CMD: error: argument --x: ...`, exit status 2), never a traceback.

Every number a command takes is finite and within the documented range of its argument
(README.md, "CLI arguments"): `number(lo, hi)` for floats, `integer_in(lo, hi)` for integers.
"""
from __future__ import annotations

import argparse
import math
from typing import Callable


def integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def positive_int(text: str) -> int:
    v = integer(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {v}")
    return v


def _g(v: float) -> str:
    return f"{v:g}"


def number(lo: float, hi: float, unit: str = "", *, open_lo: bool = False) -> Callable[[str], float]:
    """A finite float within lo..hi (lo excluded with `open_lo`), e.g. `number(0, 3600, "s", open_lo=True)`."""
    rng = f"{'(' if open_lo else ''}{_g(lo)}{', ' if open_lo else '..'}{_g(hi)}{']' if open_lo else ''}"
    suffix = f" {unit}" if unit else ""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text[:40]!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text[:40]!r}")
        if not (lo < v if open_lo else lo <= v) or not v <= hi:
            raise argparse.ArgumentTypeError(f"must be within {rng}{suffix}, got {v:g}")
        return v

    parse.__name__ = "number"
    return parse


def integer_in(lo: int, hi: int, what: str = "") -> Callable[[str], int]:
    """An integer within lo..hi, e.g. `integer_in(0, 65535, "port")`."""

    def parse(text: str) -> int:
        v = integer(text)
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{what + ' ' if what else ''}must be within {lo}..{hi}, got {v}")
        return v

    parse.__name__ = "integer"
    return parse


# the bounds several commands share
TIMEOUT = number(0.0, 600.0, "s", open_lo=True)  # waiting for a reply
DURATION = number(0.0, 86400.0, "s")  # run / record / serve for this long (0: until Ctrl-C)
PORT = integer_in(0, 65535, "port")  # a TCP port (0: any free one)
COORDINATE = number(-1000.0, 1000.0, "m")  # a position component
