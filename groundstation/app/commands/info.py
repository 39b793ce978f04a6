"""`groundstation info FILE`: topics, message counts and duration of an MCAP recording."""
from __future__ import annotations

import argparse

from groundstation.recording.reader import summarize

NAME = "info"
HELP = "show the topics, message counts and duration of an MCAP recording"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="recording (.mcap)")


def run(args: argparse.Namespace) -> int:
    s = summarize(args.file)
    print(f"{s.path}: {s.messages} messages on {len(s.counts)} topics over {s.duration:.2f} s"
          + (f" (truncated: {s.problem}; complete messages shown)" if s.truncated else ""))
    width = max((len(t) for t in s.counts), default=5)
    for topic in sorted(s.counts):
        print(f"  {topic:<{width}}  {s.counts[topic]:>8}  {s.schemas.get(topic, '')}")
    return 0
