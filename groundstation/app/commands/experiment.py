"""`groundstation experiment SCENARIO.toml --events K --seed S`: compare idle placements.

One seeded Poisson event stream served (FCFS, m closest UAVs) under the multi-class
optimal coverage, classic M = 1 coverage, a static uniform grid and parking at the start,
in the fast kinematic simulation of `groundstation.mission.experiment`. Prints a table of events
served/failed and mean / 95th-percentile waiting times, or one JSON object (`--json`).
Coverage tables are cached (`--cache-dir`); progress goes to stderr.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time

from groundstation.app.cli_args import integer as _int
from groundstation.app.cli_args import positive_int as _positive_int

NAME = "experiment"
HELP = "serve one seeded event stream under four idle placements and compare waiting times"


def _number(low_ok: bool):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(v) or v < 0 or (v == 0 and not low_ok):
            raise argparse.ArgumentTypeError(f"must be a finite number {'>=' if low_ok else '>'} 0, got {text}")
        return v
    return parse


def format_table(res) -> str:
    """The results as a fixed-width text table, then the notes."""
    ms = sorted({m for r in res.results for m in r.by_m})
    head = ["strategy", "served", "failed", "queued", "mean wait s", "p95 wait s",
            *[f"mean m={m} s" for m in ms], "idle J s^2", "flown m"]
    rows = [[r.label, str(r.served), str(r.failed), str(r.queued), f"{r.mean:.3f}", f"{r.p95:.3f}",
             *[f"{r.by_m[m]:.3f}" if m in r.by_m else "-" for m in ms], f"{r.idle_cost:.4g}", f"{r.flown:.0f}"]
            for r in res.results]
    w = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(head)]
    line = lambda cells: "  ".join(c.ljust(w[0]) if i == 0 else c.rjust(w[i]) for i, c in enumerate(cells))  # noqa: E731
    out = [f"experiment {res.scenario}", line(head), line(["-" * x for x in w]), *map(line, rows)]
    return "\n".join(out + [f"note: {n}" for n in res.notes])


def add_arguments(p: argparse.ArgumentParser) -> None:
    from groundstation.mission.experiment import STRATEGIES

    p.add_argument("scenario", metavar="SCENARIO.toml", help="scenario file (../shared/scenarios/FORMAT.md)")
    p.add_argument("--events", type=_positive_int, required=True, metavar="K", help="number of events in the stream")
    p.add_argument("--seed", type=_int, required=True, metavar="S", help="seed of the event stream")
    p.add_argument("--rate", type=_number(False), default=0.05, metavar="R",
                   help="Poisson arrival rate, events per second (default 0.05)")
    p.add_argument("--service", type=_number(True), default=3.0, metavar="T",
                   help="service time of each event, s (default 3)")
    p.add_argument("--exponential", action="store_true", help="exponential service times with mean T")
    p.add_argument("--strategies", default=",".join(STRATEGIES),
                   help=f"comma-separated subset of {','.join(STRATEGIES)} (default all)")
    p.add_argument("--restarts", type=_positive_int, default=None,
                   help="starts of the coverage optimiser (default: its own, 32)")
    p.add_argument("--cache-dir", default=None,
                   help="coverage table cache folder (default ~/.cache/groundstation/coverage/)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def run(args: argparse.Namespace) -> int:
    from groundstation.coverage import load_scenario
    from groundstation.mission.experiment import ExperimentConfig, run_experiment

    scenario = load_scenario(args.scenario)
    strategies = tuple(s.strip() for s in args.strategies.split(",") if s.strip())
    cfg = ExperimentConfig(events=args.events, seed=args.seed, rate=args.rate, service=args.service,
                           service_dist="exponential" if args.exponential else "fixed", strategies=strategies,
                           coverage_restarts=args.restarts)
    t0 = time.perf_counter()
    res = run_experiment(scenario, cfg, name=str(args.scenario), cache_dir=args.cache_dir, progress=True)
    seconds = time.perf_counter() - t0
    if args.json:
        print(json.dumps({**res.to_dict(), "seconds": round(seconds, 3)}))
    else:
        print(format_table(res))
        print(f"({seconds:.1f} s)", file=sys.stderr)
    return 0
