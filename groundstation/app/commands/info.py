"""`groundstation info FILE`: topics, message counts and duration of an MCAP recording."""
from __future__ import annotations

import argparse
import os
import sys

from groundstation.recording.reader import summarize

NAME = "info"
HELP = "show the topics, message counts and duration of an MCAP recording (and whether it is complete)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="recording (.mcap)")


def run(args: argparse.Namespace) -> int:
    s = summarize(args.file)
    lines = [f"{s.path}: {s.messages} messages on {len(s.counts)} topics over {s.duration:.2f} s"]
    if s.truncated:
        lines.append(f"  truncated: {s.problem}; the complete messages are counted below. Indexed readers "
                     f"(Foxglove) need a summary: `groundstation recover {s.path}` writes a complete copy")
    if s.bad_chunks:
        lines.append(f"  {s.bad_chunks} damaged chunk(s) skipped (CRC or compression errors)")
    width = max((len(t) for t in s.counts), default=5)
    for topic in sorted(s.counts):
        lines.append(f"  {topic:<{width}}  {s.counts[topic]:>8}  {s.schemas.get(topic, '')}")
    try:
        for line in lines:
            print(line)
        sys.stdout.flush()
    except BrokenPipeError:  # `info FILE | head`: the reader has what it wanted
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # the interpreter's own flush at exit must not fail again
    return 0
