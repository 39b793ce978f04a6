"""`groundstation coverage SCENARIO.toml`: optimal idle positions for a coverage scenario.

`--json` prints exactly FORMAT.md's object {"positions": [...], "cost": J} on stdout, J
under the scenario's `objective` ("squared": E[T^2] in s^2, the default; "mean": E[T] in s;
`--objective` overrides it); progress and notes go to stderr. `--plot out.png` draws Fig. 3/4-like panels; `--table`
also builds (and caches on disk) the configurations for every number of free UAVs.
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from groundstation.app.cli_args import integer as _int
from groundstation.app.cli_args import positive_int as _positive_int
from groundstation.core.errors import UserError

NAME = "coverage"
MAX_TABLE = 64                   # speed multisets precomputed by --table at most
HELP = "optimal placement of idle UAVs for events needing m UAVs (FORMAT.md scenario)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", metavar="SCENARIO.toml", help="scenario file (../shared/scenarios/FORMAT.md)")
    p.add_argument("--json", action="store_true", help="print only FORMAT.md's JSON object on stdout")
    p.add_argument("--plot", metavar="OUT.png", help="write a figure: density, paths, Z^1, Z^2")
    p.add_argument("--method", choices=("fast", "algorithm3"), default="fast",
                   help="fast optimiser (default) or the report's Algorithm 3 baseline")
    p.add_argument("--table", action="store_true",
                   help="also build the table of optimal configurations for k = 1..n free UAVs")
    p.add_argument("--objective", choices=("squared", "mean"), default=None,
                   help="cost to minimise: E[T^2] (squared) or E[T] (mean); default: the scenario's objective")
    p.add_argument("--seed", type=_int, default=0, help="seed of the random starts (default 0)")
    p.add_argument("--restarts", type=_positive_int, default=None,
                   help="number of starts (default: 32 fast, 1 algorithm3)")
    p.add_argument("--cache-dir", default=None,
                   help="table cache folder (default ~/.cache/groundstation/coverage/)")


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from groundstation.coverage import CoverageProblem, CoverageTable, load_scenario, optimise

    scenario = load_scenario(args.scenario)
    if args.objective is not None:
        scenario = dataclasses.replace(scenario, objective=args.objective)
    unit = "s^2" if scenario.objective == "squared" else "s"
    speeds = scenario.fleet.speeds
    problem = CoverageProblem.from_scenario(scenario)
    if args.plot:
        from groundstation.coverage.plot import check_plot_path
        check_plot_path(args.plot)
    result = optimise(problem, speeds, start=scenario.fleet.start, method=args.method,
                      restarts=args.restarts, seed=args.seed)
    if not np.isfinite(result.cost):
        raise UserError(f"{args.scenario}: no placement reaches every event: free space is split "
                        "into parts that cannot all be served")
    table = None
    if args.table:
        table = CoverageTable(scenario, method=args.method, restarts=args.restarts, seed=args.seed,
                              cache_dir=args.cache_dir, problem=problem)
        keys = table.sub_multisets()
        if len(keys) > MAX_TABLE:        # many distinct speeds: the rest is computed on demand
            keys = [k for k in keys if len(k) == scenario.fleet.n]
        table.build(keys)
    if args.plot:
        from groundstation.coverage.plot import plot_result
        plot_result(problem, result, speeds, args.plot, title=str(args.scenario))
    if args.json:
        print(json.dumps({"positions": result.positions.tolist(), "cost": result.cost}))
        return 0
    print(f"scenario {args.scenario}: {len(problem.points)} free cells, n = {scenario.fleet.n}, "
          f"levels m = {list(problem.levels)}, objective {scenario.objective}")
    print(f"J = {result.cost:.6g} {unit} ({args.method}, {result.iterations} iterations, "
          f"{result.seconds:.2f} s)")
    for i, (p, s) in enumerate(zip(result.positions, speeds)):
        print(f"  UAV {i}: speed {s:g} m/s at ({', '.join(f'{x:.3f}' for x in p)}) m")
    if table is not None:
        print(f"table ({table.path}):")
        for key in sorted(table.entries, key=lambda k: (len(k), k)):
            pos = table.positions_for(key)
            where = "; ".join("(" + ", ".join(f"{x:.2f}" for x in p) + ")" for p in pos)
            print(f"  k = {len(key)}, speeds {list(key)}: J = {table.cost_for(key):.5g} {unit} at {where}")
    if args.plot:
        print(f"plot written to {args.plot}")
    return 0
