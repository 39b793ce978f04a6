"""CLI arguments (issue 16): every number finite and in its documented range, refused by argparse in
one line with exit status 2 (never a traceback, never a run that lasts for ever); a hypothesis fuzz
of the arguments of cmd, status, fault and run: a clear refusal, or a request the station's edge
accepts as it is."""
from __future__ import annotations

import functools
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from groundstation.app.cli import build_parser, exit_past_native_threads, main, one_line
from groundstation.bus import messages as msg
from groundstation.core.errors import UserError

ISSUE_CASES = [
    (["cmd", "takeoff", "--height", "inf"], "--height"),
    (["cmd", "takeoff", "--height", "nan"], "--height"),
    (["cmd", "takeoff", "--timeout", "-1"], "--timeout"),
    (["cmd", "takeoff", "--timeout", "nan"], "--timeout"),
    (["status", "--wait", "-5"], "--wait"),
    (["status", "--wait", "1e308"], "--wait"),
    (["run", "config/demo.toml", "--duration", "nan"], "--duration"),
    (["run", "config/demo.toml", "--duration", "-5"], "--duration"),
    (["fault", "cf1", "gust", "--delay", "1e307"], "--delay"),
    (["fault", "cf1", "gust", "--duration", "1e308"], "--duration"),
    (["fault", "cf1", "motor_failure", "--motor", "9"], "--motor"),
    (["cmd", "goto", "cf1", "1", "2", "inf"], "xyz"),
    (["run", "config/demo.toml", "--console-port", "99999"], "--console-port"),
]


@pytest.mark.parametrize("argv, name", ISSUE_CASES, ids=lambda v: " ".join(v) if isinstance(v, list) else v)
def test_bad_numbers_are_one_line_and_exit_2(argv, name, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and name in err[0] and "Traceback" not in err[0], err


@pytest.mark.parametrize("argv, problem", [
    (["cmd", "gains", "cf1", "--gains", '{"pos_kp_xy": NaN}'], "finite numbers"),
    (["cmd", "gains", "cf1", "--gains", '{"pos_kp_xy": true}'], "finite numbers"),
    (["cmd", "gains", "cf1", "--gains", "[" * 5000], "not JSON"),
    (["cmd", "land", "--height", "0.5"], "only for takeoff"),
    (["fault", "cf1", "gust", "--direction", "1e-320", "0", "0"], "length of at least 0.001"),
])
def test_client_side_refusals_before_anything_is_sent(argv, problem, capsys):
    assert main(argv + ["--connect", "tcp/127.0.0.1:9"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and problem in err[0], err


def test_an_unsendable_request_is_a_user_error_not_a_traceback():
    from groundstation.bus.config import BusSection
    from groundstation.bus.session import Bus

    with Bus(BusSection(listen=[], connect=[]), listen=[]) as bus:
        with pytest.raises(UserError, match="cannot send"):
            bus.request("gs/fleet/cmd", msg.Command(action="takeoff", args={"height": math.inf}), timeout=0.2)
        with pytest.raises(UserError, match="timeout"):
            bus.request("gs/fleet/cmd", msg.Command(action="hover"), timeout=math.nan)


def test_errors_are_cut_to_one_line_and_native_threads_are_not_torn_down(monkeypatch):
    import threading

    assert one_line(UserError("first line\n\nTraceback (most recent call last):\n  ...")) == "first line"
    exits: list[int] = []
    monkeypatch.setattr("os._exit", exits.append)
    exit_past_native_threads(2)
    assert exits == []  # nothing native is running: the interpreter may shut down normally
    stop = threading.Event()
    t = threading.Thread(target=stop.wait, name="mocap-optitrack", daemon=True)
    t.start()
    try:
        exit_past_native_threads(2)
        assert exits == [2]  # a thread may sit in the mocap library: leave without tearing it down
    finally:
        stop.set()
        t.join()


# ---- the fuzz ---------------------------------------------------------------------------------
NUMBERS = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "1e308", "1e-320", "-0", "0", "-5", "1e999", "0x10", "", "1_0", "2"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10**6, 10**6).map(str),
    st.text(max_size=6),
)
OPTIONS = {
    "cmd": ["--height", "--timeout"],
    "status": ["--wait"],
    "fault": ["--duration", "--magnitude", "--motor", "--delay", "--timeout"],
    "run": ["--duration", "--console-port"],
}
POSITIONAL = {"cmd": [["takeoff"], ["goto", "cf1"], ["land", "cf2"], ["gains", "cf1"]], "status": [[]],
              "fault": [["cf1", "gust"], ["cf2", "motor_failure"], ["cf1", "battery_drop"]], "run": [["config/demo.toml"]]}


@st.composite
def argv(draw) -> list[str]:
    command = draw(st.sampled_from(sorted(OPTIONS)))
    out = [command] + draw(st.sampled_from(POSITIONAL[command]))
    if command == "cmd" and out[1] == "goto":
        out += draw(st.lists(NUMBERS, min_size=0, max_size=4))
    for opt in draw(st.lists(st.sampled_from(OPTIONS[command]), max_size=3, unique=True)):
        out += [opt, draw(NUMBERS)]
    if command == "fault" and draw(st.booleans()):
        out += ["--direction"] + draw(st.lists(NUMBERS, min_size=3, max_size=3))
    return out


def _finite_in_range(args) -> None:
    """What a parsed command line may hold: every number finite and within its documented range."""
    checks = {"height": (0.1, 10.0), "timeout": (0.0, 600.0), "wait": (0.0, 3600.0), "duration": (0.0, 86400.0),
              "magnitude": (-30.0, 30.0), "motor": (1, 4), "delay": (0.0, 3600.0), "console_port": (0, 65535)}
    for name, (lo, hi) in checks.items():
        v = getattr(args, name, None)
        if v is not None:
            assert math.isfinite(v) and lo <= v <= hi, (name, v)
    for v in list(getattr(args, "xyz", None) or []) + list(getattr(args, "direction", None) or []):
        assert math.isfinite(v) and abs(v) <= 1000


@functools.lru_cache(maxsize=1)
def _parser():
    return build_parser()  # once: building it imports and walks every command module


@settings(max_examples=400, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(args=argv())
def test_fuzz_cli_arguments_refuse_in_one_line_or_build_a_valid_request(args, capsys):
    parser = _parser()
    try:
        ns = parser.parse_args(args)
    except SystemExit as exc:
        assert exc.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err and "error:" in err[-1] and "Traceback" not in "\n".join(err)
        return
    _finite_in_range(ns)
    if ns.command in ("cmd", "fault"):
        from groundstation.app.commands import cmd, fault

        try:
            command = (cmd if ns.command == "cmd" else fault).build_command(ns)
        except UserError as exc:
            assert str(exc).strip() and "\n" not in str(exc)
            return
        # what the client would send, the station's edge reads as it is: no refusal at decode
        back = msg.decode(msg.Command, msg.encode(command), "gs/fleet/cmd", max_bytes=msg.MAX_REQUEST_BYTES)
        assert back == command
