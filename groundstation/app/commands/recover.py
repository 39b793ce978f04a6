"""`groundstation recover FILE [OUT]`: a truncated recording (killed station) as a complete, indexed file."""
from __future__ import annotations

import argparse
from pathlib import Path

from groundstation.recording.recover import recover

NAME = "recover"
HELP = "turn a truncated recording (a killed station's) into a complete, indexed MCAP file and say what was lost"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="recording (.mcap) without summary or footer")
    p.add_argument("out", nargs="?", help="output file (default FILE-recovered.mcap; must not exist)")


def run(args: argparse.Namespace) -> int:
    src = Path(args.file)
    out = Path(args.out) if args.out else src.with_name(src.stem + "-recovered.mcap")
    for line in recover(src, out).lines():
        print(line)
    return 0
