"""`groundstation experiment SCENARIO.toml --events K --seed S`: the study of idle placements x
dispatch policies x traffic levels over seeds (`groundstation.mission.experiment.run_study`).

Every setting of one traffic level and seed meets the same seeded Poisson stream, in the
fast kinematic simulation; the settings are compared with the baseline policy by paired
differences of the per-seed mean waiting times (t confidence intervals over the seeds).
Prints one table per traffic level (mean wait with its interval, p95, max, per class mean /
p95 / max, the longest any event was overtaken, the difference to the baseline), or one
JSON object (`--json`); `--cdf OUT.png` draws the waiting-time distribution of every
setting. Traffic as rates (`--rate 0.1,0.2`) or nominal utilisations it calibrates
(`--utilisation 0.4,0.7`). Coverage tables are cached (`--cache-dir`); progress on stderr.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from groundstation.app.cli_args import integer as _int
from groundstation.app.cli_args import positive_int as _positive_int
from groundstation.core.errors import UserError

NAME = "experiment"
HELP = "idle placements x dispatch policies x traffic levels over seeds: waiting times compared"


def _number(low_ok: bool):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text[:40]!r}") from None
        if not math.isfinite(v) or v < 0 or (v == 0 and not low_ok):
            raise argparse.ArgumentTypeError(f"must be a finite number {'>=' if low_ok else '>'} 0, got {text[:40]}")
        return v
    return parse


def _numbers(text: str) -> tuple[float, ...]:
    """A comma-separated list of positive finite numbers."""
    one = _number(False)
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise argparse.ArgumentTypeError("expected one or more numbers, e.g. 0.1,0.2")
    return tuple(one(t) for t in items)


def _seeds(text: str) -> tuple[int, ...]:
    """Seeds: "1,2,3" or a range "1..5"."""
    try:
        if ".." in text:
            lo, hi = (int(v) for v in text.split("..", 1))
            if not lo <= hi or hi - lo >= 1000:
                raise argparse.ArgumentTypeError(f"a range lo..hi with lo <= hi, at most 1000 seeds, got {text[:40]}")
            return tuple(range(lo, hi + 1))
        out = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected integers like 1,2,3 or 1..5, got {text[:40]!r}") from None
    if not out or len(set(out)) != len(out):
        raise argparse.ArgumentTypeError(f"need distinct seeds, got {text[:40]!r}")
    return out


def _names(text: str) -> tuple[str, ...]:
    return tuple(s.strip() for s in text.split(",") if s.strip())


def _f(x, spec: str = ".3f") -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def _line(cells: list[str], w: list[int]) -> str:
    return "  ".join(c.ljust(w[i]) if i < 2 else c.rjust(w[i]) for i, c in enumerate(cells))


def format_table(res) -> str:
    """A study (StudyResult) as one fixed-width table per traffic level, then the notes."""
    from groundstation.mission.experiment import LABELS, POLICY_LABELS

    c = res.config
    ref = POLICY_LABELS[c.reference]
    ci = f"{100 * c.confidence:.0f}% CI"
    out = [f"experiment {res.scenario}: {c.events} events x {len(c.seeds)} seeds "
           f"({', '.join(map(str, c.seeds))}), service {c.service:g} s {c.service_dist}; baseline {ref}"]
    ms = sorted({int(m) for s in res.settings for r in s.runs for m in r.ms})
    for k, (rate, util) in enumerate(zip(res.rates, res.utilisations)):
        head = ["placement", "policy", "served", "failed", "mean wait s", ci, "p95 s", "max s",
                *[f"m={m} mean/p95/max s" for m in ms], "overtaken max s", f"vs {ref} s", ci, "%"]
        rows = []
        for s in res.settings:
            if s.level != k:
                continue
            d = res.summary(s)
            cls = d["by_class"]
            vs = d.get("vs_baseline")
            rows.append([LABELS[s.placement], POLICY_LABELS[s.policy], str(d["served"]), str(d["failed"]),
                         _f(d["mean_wait"]), f"{_f(d['mean_wait_ci'][0])} .. {_f(d['mean_wait_ci'][1])}",
                         _f(d["p95_wait"]), _f(d["max_wait"]),
                         *[(f"{cls[str(m)]['mean']:.2f}/{cls[str(m)]['p95']:.1f}/{cls[str(m)]['max']:.1f}"
                            if str(m) in cls else "-") for m in ms],
                         _f(d["max_overtaken"], ".1f"),
                         "-" if vs is None else _f(vs["diff"], "+.3f"),
                         "-" if vs is None else f"{_f(vs['ci'][0], '+.3f')} .. {_f(vs['ci'][1], '+.3f')}",
                         "-" if vs is None else _f(vs["relative"], "+.1f")])
        w = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(head)]
        out += ["", f"traffic: rate {rate:.4g} events/s (nominal utilisation {util:.2f})", _line(head, w),
                _line(["-" * x for x in w], w), *(_line(r, w) for r in rows)]
    return "\n".join(out + [""] + [f"note: {n}" for n in res.notes])


def format_run(res) -> str:
    """One stream under several placements (ExperimentResult) as a table, then the notes."""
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


def check_figure_path(path: str, flag: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = Path(path)
    if not p.parent.is_dir():
        raise UserError(f"{flag}: folder {p.parent} does not exist")
    kinds = plt.figure().canvas.get_supported_filetypes()
    plt.close("all")
    if p.suffix.lstrip(".").lower() not in kinds:
        raise UserError(f"{flag}: unknown figure format {p.suffix!r} (use one of {', '.join(sorted(kinds))})")


def plot_cdf(res, path: str) -> None:
    """Empirical distribution of the waiting times (all seeds pooled): one panel per traffic
    level and placement, one curve per policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from groundstation.mission.experiment import LABELS, POLICY_LABELS

    c = res.config
    rows, cols = len(res.rates), len(c.placements)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
    for k, rate in enumerate(res.rates):
        for j, p in enumerate(c.placements):
            ax = axes[k][j]
            for q in c.policies:
                w = np.sort(res.setting(p, q, k).pooled()[0])
                if len(w):
                    ax.step(w, np.arange(1, len(w) + 1) / len(w), where="post",
                            label=f"{POLICY_LABELS[q]} (mean {w.mean():.2f} s)")
            ax.set_title(f"{LABELS[p]}\nrate {rate:.3g}/s, utilisation {res.utilisations[k]:.2f}", fontsize=9)
            ax.set_xlabel("waiting time (s)")
            ax.set_ylabel("fraction of events")
            ax.set_ylim(0, 1.01)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(f"{Path(str(res.scenario)).stem}: waiting time CDF, {c.events} events x {len(c.seeds)} seeds",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from groundstation.mission.experiment import PLACEMENTS, POLICIES, STRATEGIES

    p.add_argument("scenario", metavar="SCENARIO.toml", help="scenario file (../shared/scenarios/FORMAT.md)")
    p.add_argument("--events", type=_positive_int, required=True, metavar="K", help="events in each run's stream")
    seeds = p.add_mutually_exclusive_group(required=True)
    seeds.add_argument("--seed", type=_int, metavar="S", help="one seed of the event stream")
    seeds.add_argument("--seeds", type=_seeds, metavar="LIST", help="seeds: 1,2,3 or 1..5 (paired comparisons)")
    traffic = p.add_mutually_exclusive_group()
    traffic.add_argument("--rate", type=_numbers, default=None, metavar="R[,R...]",
                         help="Poisson arrival rates, events per second (default 0.05)")
    traffic.add_argument("--utilisation", type=_numbers, default=None, metavar="U[,U...]",
                         help="nominal utilisations of the fleet, each calibrated to a rate (e.g. 0.4,0.7)")
    p.add_argument("--policies", default="fcfs", type=_names,
                   help=f"comma-separated dispatch policies among {','.join(POLICIES)} (default fcfs)")
    p.add_argument("--strategies", "--placements", dest="placements", default=",".join(STRATEGIES), type=_names,
                   help=f"comma-separated idle placements among {','.join(PLACEMENTS)} (default {','.join(STRATEGIES)})")
    p.add_argument("--baseline", default=None, help="policy the others are compared with (default fcfs, if studied)")
    p.add_argument("--max-overtake", type=_number(True), default=None, metavar="S",
                   help="sequential policy: seconds an event may be overtaken before it is due (default 30)")
    p.add_argument("--service", type=_number(True), default=3.0, metavar="T",
                   help="service time of each event, s (default 3)")
    p.add_argument("--exponential", action="store_true", help="exponential service times with mean T")
    p.add_argument("--restarts", type=_positive_int, default=None,
                   help="starts of the coverage optimiser (default: its own, 32)")
    p.add_argument("--cache-dir", default=None,
                   help="coverage table cache folder (default ~/.cache/groundstation/coverage/)")
    p.add_argument("--cdf", metavar="OUT.png", default=None, help="write the waiting-time CDF of every setting")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from groundstation.coverage import load_scenario
    from groundstation.mission.experiment import StudyConfig, run_study

    if args.cdf:
        check_figure_path(args.cdf, "--cdf")
    scenario = load_scenario(args.scenario)
    base = StudyConfig(events=1)
    dispatch = base.dispatch
    if args.max_overtake is not None:
        dispatch = dataclasses.replace(dispatch, max_overtake=args.max_overtake)
    cfg = StudyConfig(events=args.events, seeds=args.seeds or (args.seed,),
                      rates=() if args.utilisation else (args.rate or (0.05,)), utilisations=args.utilisation or (),
                      placements=args.placements, policies=args.policies, baseline=args.baseline,
                      service=args.service, service_dist="exponential" if args.exponential else "fixed",
                      dispatch=dispatch, coverage_restarts=args.restarts)
    res = run_study(scenario, cfg, name=str(args.scenario), cache_dir=args.cache_dir, progress=True)
    if args.cdf:
        plot_cdf(res, args.cdf)
    if args.json:
        print(json.dumps({**res.to_dict(), "seconds": round(res.seconds, 3)}))
    else:
        print(format_table(res))
        if args.cdf:
            print(f"CDF plot written to {args.cdf}")
        print(f"({res.seconds:.1f} s)", file=sys.stderr)
    return 0
