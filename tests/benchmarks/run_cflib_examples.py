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
import math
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
    port: int | None = None  # first UDP port (default: free ports); cflib's UDP scan probes 19850..19859
    expect: str = ""  # a regex the output must match for "runs" (e.g. the scan finding the drone)
    args: list[str] = field(default_factory=list)  # command-line arguments its usage requires
    files: dict[str, str] = field(default_factory=dict)  # input files its usage requires (in its cwd)


# cflib 0.1.34's examples/ (the rest moved to bitcraze/crazyflie-demos in 0.1.32).
EXAMPLES_0134: list[Example] = [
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

LH = "needs a Lighthouse deck and base stations"
MOCAP = "needs a motion-capture system (Qualisys / motioncapture) streaming to the script"
# cflib 0.1.31's examples/: the last release with the full set, written against that cflib's API.
EXAMPLES_0131: list[Example] = [
    Example("aideck/fpv.py", skip="needs an AI deck (its Wi-Fi camera stream)"),
    Example("autonomy/autonomous_sequence.py"),
    Example("autonomy/autonomous_sequence_high_level.py"),
    Example("autonomy/autonomous_sequence_high_level_compressed.py"),
    # its own position_params: drone k at angle k*pi/4, radius 1 or sqrt(2) (a square)
    Example("autonomy/circling_square_demo.py", drones=8,
            starts=[(round(r * math.cos(a * math.pi / 4), 3), round(r * math.sin(a * math.pi / 4), 3))
                    for a, r in zip(range(8), [1.0, math.sqrt(2.0)] * 4)]),
    Example("autonomy/full_state_setpoint_demo.py"),
    Example("autonomy/motion_commander_demo.py"),
    Example("autonomy/position_commander_demo.py"),
    Example("cfbridge.py", skip="needs a Crazyradio: bridges the radio's raw ESB link to MAVLink"),
    Example("color_led_deck/color_led_cycle.py", skip="needs the Color LED deck"),
    Example("color_led_deck/color_led_set.py", skip="needs the Color LED deck"),
    Example("console/console.py", loops=True),
    Example("generic_led_deck/led_cycle.py", skip="needs an LED deck"),
    Example("led-ring/led_mem_set.py", skip="needs the LED-ring deck"),
    Example("led-ring/led_param_set.py", skip="needs the LED-ring deck"),
    Example("led-ring/led_timing.py", skip="needs the LED-ring deck"),
    Example("lighthouse/lighthouse_config_visualization.py", skip=LH),
    Example("lighthouse/lighthouse_mass_upload.py", skip=LH),
    Example("lighthouse/lighthouse_openvr_grab.py", skip=LH + " and a VR controller (openvr)"),
    Example("lighthouse/lighthouse_openvr_grab_color.py", skip=LH + " and a VR controller (openvr)"),
    Example("lighthouse/lighthouse_openvr_multigrab.py", skip=LH + " and a VR controller (openvr)"),
    Example("lighthouse/multi_bs_geometry_estimation.py", skip=LH),
    Example("lighthouse/read_lighthouse_mem.py", skip="needs a Lighthouse deck (lighthouse memories)"),
    Example("lighthouse/write_lighthouse_mem.py", skip="needs a Lighthouse deck (lighthouse memories)"),
    Example("link_quality/latency.py", loops=True),
    Example("loco_nodes/lps_reboot_to_bootloader.py", skip="needs Loco Positioning anchors"),
    Example("logging/basiclog.py"),
    Example("logging/basiclog_sync.py"),
    Example("memory/erase_ow.py", skip="needs a deck: erases a deck's 1-wire EEPROM"),
    Example("memory/flash_memory.py", skip="needs a deck with flashable memory"),
    Example("memory/read_deck_mem.py"),
    Example("memory/read_eeprom.py"),
    Example("memory/read_l5.py", skip="needs a deck with a VL53L5 sensor"),
    Example("memory/read_ow.py", skip="needs a deck: reads the decks' 1-wire EEPROMs"),
    Example("memory/read_paa3905.py", skip="needs a Flow deck v2 with a PAA3905 sensor"),
    Example("memory/write_eeprom.py"),
    Example("memory/write_ow.py", skip="needs a deck: writes a deck's 1-wire EEPROM"),
    Example("mocap/mocap_hl_commander.py", skip=MOCAP),
    Example("mocap/mocap_swarm.py", skip=MOCAP),
    Example("mocap/mocap_swarm_multi_commander.py", skip=MOCAP),
    Example("mocap/qualisys_hl_commander.py", skip=MOCAP),
    Example("motors/multiramp.py", drones=2, starts=[(0.0, 0.0), (1.0, 0.0)]),
    Example("motors/ramp.py"),
    Example("multiranger/multiranger_pointcloud.py", skip="needs the Multi-ranger and Flow decks"),
    Example("multiranger/multiranger_push.py", skip="needs the Multi-ranger and Flow decks"),
    Example("multiranger/multiranger_wall_following.py", skip="needs the Multi-ranger and Flow decks"),
    Example("parameters/basicparam.py"),
    Example("parameters/persistent_params.py"),
    # its -f FILE has no default in 0.1.31: given a file with the content its docstring shows
    Example("parameters/persistent_params_from_file.py", args=["-f", "params.yaml"],
            files={"params.yaml": "params:\n  activeMarker.back:\n    default_value: 3\n    is_stored: true\n"
                                  "    stored_value: 30\ntype: persistent_param_state\nversion: '1'\n"}),
    Example("positioning/flowsequence_sync.py"),
    Example("positioning/initial_position.py"),
    Example("positioning/matrix_light_printer.py", skip="needs the LED-ring deck"),
    Example("radio/radio_test.py", skip="needs a Crazyradio (tests the dongle itself)"),
    Example("radio/scan.py", port=19850, expect=r"udp://"),
    Example("step-by-step/sbs_connect_log_param.py"),
    Example("step-by-step/sbs_motion_commander.py",
            skip="needs a Flow deck: waits for deck.bcFlow2 and exits 'No flow deck detected!' without one"),
    Example("step-by-step/sbs_swarm.py", drones=4, starts=[(0.5, 1.5), (1.5, 1.5), (1.5, 0.5), (0.5, 0.5)]),
    Example("swarm/asynchronized_swarm.py", drones=2, starts=[(0.0, 0.0), (1.0, 0.0)]),
    # its comment: drone k starts under its first setpoint, x0 = 0.4 k to the side on y = 0
    Example("swarm/christmas_tree.py", drones=8,
            starts=[(0.4, 0.0), (0.8, 0.0), (1.2, 0.0), (1.6, 0.0), (-0.4, 0.0), (-0.8, 0.0), (-1.2, 0.0), (-1.6, 0.0)]),
    Example("swarm/hl_commander_swarm.py", drones=2, starts=[(0.0, 0.0), (1.5, 0.0)]),
    Example("swarm/leader_follower.py", drones=2, starts=[(0.0, 0.0), (1.0, 0.0)]),
    # its layout: each drone under its sequence's first point
    Example("swarm/swarm_sequence.py", drones=10,
            starts=[(0.7, -1.0), (0.7, -0.4), (0.7, 0.4), (0.7, 1.0), (0.0, -0.4), (0.0, 0.4),
                    (-0.7, -1.0), (-0.7, -0.4), (-0.7, 0.4), (-0.7, 1.0)]),
    # its layout: one in the centre, four 0.5 m around it
    Example("swarm/swarm_sequence_circle.py", drones=5,
            starts=[(0.0, 0.0), (0.5, 0.0), (0.0, 0.5), (-0.5, 0.0), (0.0, -0.5)]),
    # its comments: startup positions [-0.5, -0.5], [0, 0], [0.5, 0.5]
    Example("swarm/synchronized_sequence.py", drones=3, starts=[(-0.5, -0.5), (0.0, 0.0), (0.5, 0.5)]),
]
EXAMPLE_SETS = {"0.1.34": EXAMPLES_0134, "0.1.31": EXAMPLES_0131}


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


def fetch_examples(cache: Path, v: str) -> Path:
    """examples/ of the cflib sdist of version `v`, downloaded once into `cache`."""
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


def run_one(ex: Example, src: Path, timeout: float, python: str, hardware: bool = False) -> Result:
    if ex.skip and not hardware:
        return Result(ex.path, "skipped", None, 0.0, ex.skip)
    if ex.starts is not None:
        starts = np.array([[x, y, 0.0] for x, y in ex.starts])
    else:
        starts = np.zeros((ex.drones, 3))  # the origin, where the absolute sequences expect the drone
    ports = list(range(ex.port, ex.port + ex.drones)) if ex.port else None
    sitl = Sitl([f"cf{k + 1}" for k in range(ex.drones)], starts, ports=ports, broadcast_port=None, seed=1).start()
    work = Path(tempfile.mkdtemp(prefix="cfex-"))
    try:
        shutil.copytree(src, work, dirs_exist_ok=True)
        shutil.rmtree(work / "cache", ignore_errors=True)
        (work / "cache").mkdir()
        script = work / ex.path
        for name, text in ex.files.items():
            (work / name).write_text(text)
        if ex.drones > 1:  # a hard-coded URI list: the same list, the simulated drones' URIs
            text = script.read_text()
            radios = list(dict.fromkeys(re.findall(r"radio://[0-9]+/[0-9]+/[0-9A-Z]+(?:/[0-9A-Fa-f]{10})?", text)))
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
            proc = subprocess.Popen([python, str(script), *ex.args], cwd=work, env=env, stdout=f, stderr=subprocess.STDOUT,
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
        if ex.skip:  # run anyway (--hardware): a deckless drone must make it fail, not hang
            result = ("hw: hangs" if alive else "hw: fails fast" if rc != 0 else "hw: exit 0")
            err = err or (lines[-1].strip() if lines else "")
            if result == "runs" and ex.expect and not re.search(ex.expect, "\n".join(lines)):
                result, err = "fails", f"output lacks {ex.expect!r}"
        return Result(ex.path, result, rc, round(seconds, 1), err, [round(float(z), 2) for z in zmax], crashed, end,
                      lines[-40:])
    finally:
        sitl.stop()
        shutil.rmtree(work, ignore_errors=True)


def markdown(results: list[Result], examples: list[Example]) -> str:
    ex_skip = {e.path: e.skip for e in examples}
    rows = ["| example | result | notes |", "|---|---|---|"]
    for r in results:
        if r.result == "skipped" or r.result.startswith("hw:"):
            how = (f"; run anyway: {r.result[4:]} (exit {r.rc}, {r.seconds} s: {r.last_error or 'no error'})"
                   if r.result != "skipped" else "")
            rows.append(f"| `{r.example}` | needs hardware | {ex_skip.get(r.example, '')}{how} |")
            continue
        what = f"{r.result} (exit {r.rc}, {r.seconds} s)" if r.rc is not None else f"{r.result} ({r.seconds} s)"
        track = f"peak {max(r.zmax):.2f} m, crashed {any(r.crashed)}"
        rows.append(f"| `{r.example}` | {what} | {track}; {r.last_error or 'no error'} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=Path, help="an examples/ folder (default: the --release sdist's)")
    ap.add_argument("--release", choices=sorted(EXAMPLE_SETS), default=None,
                    help="which release's examples (default: the installed cflib's; 0.1.31 is the last full set)")
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "cflib-sdist")
    ap.add_argument("--only", nargs="*", default=None, help="substrings of example paths to run")
    ap.add_argument("--timeout", type=float, default=90.0)
    ap.add_argument("--json", type=Path, help="write the results here")
    ap.add_argument("--hardware", action="store_true",
                    help="also run the examples that need hardware: each must fail (non-zero exit), not hang")
    args = ap.parse_args(argv)
    from importlib.metadata import version

    release = args.release or version("cflib")
    if release not in EXAMPLE_SETS:
        ap.error(f"no example list for cflib {release}; known: {sorted(EXAMPLE_SETS)}")
    src = args.examples or fetch_examples(args.cache, release)
    print(f"cflib {version('cflib')} installed; examples of cflib {release} from {src}", flush=True)
    chosen = [e for e in EXAMPLE_SETS[release] if not args.only or any(s in e.path for s in args.only)]
    results = []
    for ex in chosen:
        r = run_one(ex, src, args.timeout, sys.executable, args.hardware)
        results.append(r)
        print(f"== {r.example}: {r.result} rc={r.rc} {r.seconds}s zmax={r.zmax} crashed={r.crashed} "
              f"end={r.end} | {r.last_error}", flush=True)
        for line in r.tail:
            print("   " + line, flush=True)
    print()
    print(markdown(results, chosen))
    tried = [r for r in results if r.result != "skipped" and not any(e.skip for e in chosen if e.path == r.example)]
    ok = [r for r in tried if r.result.startswith("runs")]
    hw = [r for r in results if r not in tried]
    print(f"\n{len(ok)} of {len(tried)} run unmodified; {len(hw)} need hardware"
          + (f", run anyway: {sum(r.result == 'hw: fails fast' for r in hw)} fail fast, "
                                 f"{sum(r.result == 'hw: exit 0' for r in hw)} exit 0, {sum(r.result == 'hw: hangs' for r in hw)} hang" if args.hardware else ""))
    if args.json:
        args.json.write_text(json.dumps([asdict(r) for r in results], indent=1))
    return 0 if len(ok) == len(tried) else 1


if __name__ == "__main__":
    sys.exit(main())
