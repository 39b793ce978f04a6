"""Run the official cflib example scripts against `groundstation sitl` (issue 17).

    .venv/bin/python tests/benchmarks/run_cflib_examples.py [--examples DIR] [--only NAME ...]
                                                            [--timeout 90] [--json OUT]

The examples are the `examples/` folder of the cflib source distribution that matches the
installed cflib (`pip download --no-binary :all: cflib==<installed>`, cached in
`--cache`), unless `--examples DIR` points at a copy. Each example runs unmodified but for
its URI: in a fresh copy of the folder (so `./cache` starts empty, as on a first run), with
`CFLIB_URI` set to a fresh one-drone `Sitl` (what `cflib.utils.uri_helper.uri_from_env`
reads); an example whose URIs are a hard-coded list (`sbs_swarm.py`) gets that list's
radio URIs replaced by the simulated drones' URIs, nothing else. It gets `--timeout`
seconds. Recorded: exit code, duration, the last error line of its output, and the
simulated drone's track (highest point, crashed or not, end position) so that "exit 0"
without leaving the floor is visible.

Results: `runs` (exit 0), `runs (alive at timeout)` for an example that loops until Ctrl-C
by design and was alive and error-free when stopped, otherwise `fails` (non-zero exit),
`hangs` (alive at the timeout though it should end). Examples that need hardware a
deckless Crazyflie 2.1 lacks are listed as skipped with the reason. Not a pytest test.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from sim.crtp.sitl import Sitl  # noqa: E402


@dataclass
class Example:
    path: str  # relative to examples/
    loops: bool = False  # runs until Ctrl-C by design
    drones: int = 1
    starts: list[tuple[float, float]] | None = None
    skip: str = ""  # why it needs hardware a deckless Crazyflie 2.1 lacks
    note: str = ""


# cflib 0.1.34's examples/ (the rest moved to bitcraze/crazyflie-demos before that release).
EXAMPLES: list[Example] = [
    Example("autonomy/autonomous_sequence.py"),
    Example("autonomy/autonomous_sequence_high_level.py"),
    Example("autonomy/motion_commander_demo.py"),
    Example("logging/basiclog.py"),
    Example("logging/basiclog_sync.py"),
    Example("parameters/basicparam.py"),
    Example("parameters/persistent_params.py"),
    Example("parameters/persistent_params_from_file.py"),
    Example("step-by-step/sbs_connect_log_param.py"),
    # its own layout comment: 0 and 1 in front 1 m apart, 3 and 2 behind, X forward
    Example("step-by-step/sbs_swarm.py", drones=4,
            starts=[(0.5, 1.5), (1.5, 1.5), (1.5, 0.5), (0.5, 0.5)]),
    Example("step-by-step/sbs_motion_commander.py",
            skip="needs a Flow deck: waits for deck.bcFlow2 and exits 'No flow deck detected!' without one"),
    Example("lighthouse/multi_bs_geometry_estimation.py", skip="needs a Lighthouse deck and base stations"),
    Example("lighthouse/upload_geos.py", skip="needs a Lighthouse deck (lighthouse memories)"),
]


@dataclass
class Result:
    example: str
    result: str
    rc: int | None
    seconds: float
    last_error: str = ""
    zmax: list[float] = field(default_factory=list)
    crashed: list[bool] = field(default_factory=list)
    end: list[list[float]] = field(default_factory=list)
    tail: list[str] = field(default_factory=list)


def fetch_examples(cache: Path) -> Path:
    """examples/ of the cflib sdist matching the installed cflib, downloaded once into `cache`."""
    from importlib.metadata import version

    v = version("cflib")
    out = cache / f"cflib-{v}"
    if not (out / "examples").is_dir():
        cache.mkdir(parents=True, exist_ok=True)
        subprocess.run([sys.executable, "-m", "pip", "download", "--no-deps", "--no-binary", ":all:",
                        f"cflib=={v}", "-d", str(cache), "-q"], check=True)
        with tarfile.open(cache / f"cflib-{v}.tar.gz") as tf:
            tf.extractall(cache, filter="data")
    return out / "examples"


ERROR_RE = re.compile(r"(\w*Error\b|\w*Exception\b|Traceback|\b[Ff]ailed\b|not in TOC|Could not|\bTimeout\b|timed out)")


def last_error(lines: list[str]) -> str:
    for line in reversed(lines):
        if ERROR_RE.search(line) and "DeprecationWarning" not in line:
            return line.strip()
    return ""


def run_one(ex: Example, src: Path, timeout: float, python: str) -> Result:
    if ex.skip:
        return Result(ex.path, "skipped", None, 0.0, ex.skip)
    if ex.starts is not None:
        starts = np.array([[x, y, 0.0] for x, y in ex.starts])
    else:
        starts = np.array([[1.0, 1.0, 0.0]] * ex.drones)
    sitl = Sitl([f"cf{k + 1}" for k in range(ex.drones)], starts, broadcast_port=None, seed=1).start()
    work = Path(tempfile.mkdtemp(prefix="cfex-"))
    try:
        shutil.copytree(src, work, dirs_exist_ok=True)
        shutil.rmtree(work / "cache", ignore_errors=True)
        (work / "cache").mkdir()
        script = work / ex.path
        if ex.drones > 1:  # a hard-coded URI list: the same list, the simulated drones' URIs
            text = script.read_text()
            radios = list(dict.fromkeys(re.findall(r"radio://[0-9]+/[0-9]+/[0-9A-Z]+/[0-9A-Fa-f]{10}", text)))
            if len(radios) < ex.drones:
                raise RuntimeError(f"{ex.path}: found {len(radios)} radio URIs, expected {ex.drones}")
            for old, new in zip(radios, sitl.uris):
                text = text.replace(old, new)
            script.write_text(text)
        env = dict(os.environ, CFLIB_URI=sitl.uris[0], PYTHONUNBUFFERED="1")
        log = work / "output.log"
        zmax = np.zeros(ex.drones)
        t0 = time.monotonic()
        with open(log, "w") as f:
            proc = subprocess.Popen([python, str(script)], cwd=work, env=env, stdout=f, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True)
            while proc.poll() is None and time.monotonic() - t0 < timeout:
                with sitl.server.lock:
                    zmax = np.maximum(zmax, sitl.world.positions[:, 2])
                time.sleep(0.05)
            alive = proc.poll() is None
            if alive:
                proc.send_signal(2)  # Ctrl-C, as a user stops a looping example
                try:
                    proc.wait(5)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        seconds = time.monotonic() - t0
        lines = log.read_text(errors="replace").splitlines()
        with sitl.server.lock:
            crashed = [bool(c) for c in sitl.world.crashed]
            end = [[round(float(v), 2) for v in row] for row in sitl.world.positions]
        err = last_error(lines)
        if alive:
            # the output up to the Ctrl-C must be error-free (the KeyboardInterrupt itself is ours)
            pre = [ln for ln in lines if "KeyboardInterrupt" not in ln]
            cut = next((k for k, ln in enumerate(lines) if "KeyboardInterrupt" in ln or ln.startswith("Traceback")), None)
            err = last_error(pre[:cut] if cut is not None else pre)
            result = ("runs (alive at timeout)" if ex.loops and not err else "hangs")
            rc = None
        else:
            rc = proc.returncode
            result = "runs" if rc == 0 and not any(crashed) else "fails"
        return Result(ex.path, result, rc, round(seconds, 1), err, [round(float(z), 2) for z in zmax], crashed, end,
                      lines[-40:])
    finally:
        sitl.stop()
        shutil.rmtree(work, ignore_errors=True)


def markdown(results: list[Result]) -> str:
    rows = ["| example | result | notes |", "|---|---|---|"]
    for r in results:
        if r.result == "skipped":
            rows.append(f"| `{r.example}` | needs hardware | {r.last_error} |")
            continue
        what = f"{r.result} (exit {r.rc}, {r.seconds} s)" if r.rc is not None else f"{r.result} ({r.seconds} s)"
        track = f"peak {max(r.zmax):.2f} m, crashed {any(r.crashed)}"
        rows.append(f"| `{r.example}` | {what} | {track}; {r.last_error or 'no error'} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=Path, help="an examples/ folder (default: the installed cflib's sdist)")
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "cflib-sdist")
    ap.add_argument("--only", nargs="*", default=None, help="substrings of example paths to run")
    ap.add_argument("--timeout", type=float, default=90.0)
    ap.add_argument("--json", type=Path, help="write the results here")
    args = ap.parse_args(argv)
    src = args.examples or fetch_examples(args.cache)
    chosen = [e for e in EXAMPLES if not args.only or any(s in e.path for s in args.only)]
    results = []
    for ex in chosen:
        r = run_one(ex, src, args.timeout, sys.executable)
        results.append(r)
        print(f"== {r.example}: {r.result} rc={r.rc} {r.seconds}s zmax={r.zmax} crashed={r.crashed} "
              f"end={r.end} | {r.last_error}", flush=True)
        for line in r.tail:
            print("   " + line, flush=True)
    print()
    print(markdown(results))
    tried = [r for r in results if r.result != "skipped"]
    ok = [r for r in tried if r.result.startswith("runs")]
    print(f"\n{len(ok)} of {len(tried)} run unmodified ({len(results) - len(tried)} need hardware, not run)")
    if args.json:
        args.json.write_text(json.dumps([asdict(r) for r in results], indent=1))
    return 0 if len(ok) == len(tried) else 1


if __name__ == "__main__":
    sys.exit(main())
