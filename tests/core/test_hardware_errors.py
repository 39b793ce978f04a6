"""Hardware faults as one actionable line and exit status 2 (issue 16): no Crazyradio (with the udev
hint), radio busy or not permitted, URI unreachable (no retry spin), a mocap host that does not
answer (a probe with a connect timeout), cflib's logging tamed; never a flood of tracebacks and
never an abort. Runs without hardware: this machine has no Crazyradio (tests that need that skip
otherwise) and the mocap servers are silent loopback sockets."""
from __future__ import annotations

import logging
import socket
import subprocess
import sys
import textwrap
import threading
import time

import pytest

from drivers.base import DriverError
from drivers.crazyflie import UDEV_HINT, link_failure, tame_cflib_logging
from drivers.mocap import MocapPoseSource, probe_server
from groundstation.core.errors import UserError

TRACEBACK = ("Couldn't load link driver: {}\n\nTraceback (most recent call last):\n  File \"cflib/crtp/radiodriver.py\", "
             "line 260, in connect\n    self._radio = RadioManager.open(devid)\nException: {}")


@pytest.mark.parametrize("cause, words, retry", [
    ("Cannot find a Crazyradio Dongle", ["no Crazyradio found", "udev rule", "re-plug"], False),
    ("[Errno 13] Access denied (insufficient permissions)", ["no permission", "udev rule"], False),
    ("[Errno 16] Resource busy", ["busy", "another program"], False),
    ("Cannot find radio with serial BANANA", ["no Crazyradio with serial"], False),
    ("No backend available", ["libusb"], False),
    ("Too many packets lost", ["no answer from the Crazyflie within 5.0 s", "switched on", "channel"], True),
])
def test_cflib_failures_become_one_actionable_line(cause, words, retry):
    text, again = link_failure("cf1", "radio://0/80/2M/E7E7E7E701", TRACEBACK.format(cause, cause), 5.0)
    assert "\n" not in text and "Traceback" not in text and text.startswith("cf1: cannot connect to radio://0/80/2M/")
    for w in words:
        assert w in text, text
    assert again is retry


def _no_crazyradio() -> bool:
    try:
        from cflib.drivers.crazyradio import get_serials

        return not get_serials()
    except Exception:  # no libusb at all: no Crazyradio either
        return True


@pytest.mark.skipif(not _no_crazyradio(), reason="a Crazyradio is plugged in")
def test_connecting_without_a_crazyradio_fails_at_once_with_the_udev_hint():
    from drivers.crazyflie import CrazyflieDriver
    from drivers.radio import RadioConfig

    d = CrazyflieDriver("cf1", "radio://0/80/2M/E7E7E7E701", RadioConfig(toc_cache=""))
    t0 = time.monotonic()
    try:
        with pytest.raises(DriverError) as err:
            d.connect(timeout=20.0)
    finally:
        d.disconnect()
    assert time.monotonic() - t0 < 5.0  # no retrying for the whole 20 s (the old loop made 27,000 attempts)
    assert "no Crazyradio found" in str(err.value) and UDEV_HINT in str(err.value) and "\n" not in str(err.value)
    assert logging.getLogger("cflib").level == logging.CRITICAL  # cflib's own tracebacks are not printed


def test_cflib_records_are_cut_to_one_line_and_repeats_dropped():
    tame_cflib_logging()
    from drivers.crazyflie import _ONE_LINE

    def record(text: str) -> logging.LogRecord:
        return logging.LogRecord("cflib.crazyflie", logging.ERROR, __file__, 1, "%s", (text,), None)

    first = record("Couldn't load link driver: Cannot find a Crazyradio Dongle\n\nTraceback ...\n  File x")
    assert _ONE_LINE.filter(first) and first.getMessage() == "Couldn't load link driver: Cannot find a Crazyradio Dongle"
    assert not any(_ONE_LINE.filter(record("Couldn't load link driver: Cannot find a Crazyradio Dongle\n\nmore"))
                   for _ in range(1000))  # the flood: one line per 10 s
    other = logging.LogRecord("groundstation.x", logging.ERROR, __file__, 1, "a\nb", (), None)
    assert _ONE_LINE.filter(other) and other.getMessage() == "a\nb"  # our own records pass unchanged


@pytest.fixture
def silent_udp():
    """A UDP port on loopback that receives and never answers (a mocap host that does not answer)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    yield s.getsockname()[1]
    s.close()


def test_a_silent_mocap_host_is_an_error_after_the_connect_timeout(silent_udp):
    t0 = time.monotonic()
    with pytest.raises(ConnectionError) as err:
        probe_server("optitrack", f"127.0.0.1:{silent_udp}", 0.3)
    assert 0.25 < time.monotonic() - t0 < 3.0
    assert "no answer within 0.3 s" in str(err.value) and "[mocap] host" in str(err.value) and "NatNet" in str(err.value)
    with pytest.raises(ConnectionError, match="cannot resolve"):
        probe_server("vicon", "no-such-host.invalid", 0.3)


def test_a_mocap_library_that_blocks_is_given_up_after_the_timeout():
    release = threading.Event()

    def blocking_connect(kind, options):
        release.wait(10)  # a library call that waits for the host (and lets other threads run)
        raise RuntimeError("late")

    t0 = time.monotonic()
    try:
        with pytest.raises(ConnectionError, match="no answer within 0.3 s"):
            MocapPoseSource("optitrack", "192.0.2.1", {"cf1": "cf1"}, connect=blocking_connect, connect_timeout=0.3)
    finally:
        release.set()
    assert time.monotonic() - t0 < 3.0


def _config(tmp_path, mocap: str, pack: bool, port: int) -> str:
    p = tmp_path / "hw.toml"
    p.write_text(textwrap.dedent(f"""
        [arena]
        size = [4.0, 4.0]
        resolution = 0.1
        [[drone]]
        name = "cf1"
        driver = "crazyflie"
        uri = "radio://0/80/2M/E7E7E7E701"
        start = [1.0, 1.0, 0.0]
        [mocap]
        {mocap}
        [radio]
        pack_poses = {'true' if pack else 'false'}
        [recording]
        enabled = false
        [bus]
        listen = ["tcp/127.0.0.1:{port}"]
        """))
    return str(p)


def test_run_with_a_silent_mocap_host_stops_in_one_line(tmp_path, port, silent_udp, capsys):
    from groundstation.app.cli import main

    cfg = _config(tmp_path, f'kind = "optitrack"\nhost = "127.0.0.1:{silent_udp}"\nconnect_timeout = 0.5', False, port)
    t0 = time.monotonic()
    assert main(["run", cfg]) == 2
    assert time.monotonic() - t0 < 30
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "mocap optitrack" in err[0] and "no answer within 0.5 s" in err[0], err


@pytest.mark.skipif(not _no_crazyradio(), reason="a Crazyradio is plugged in")
def test_run_without_a_crazyradio_exits_2_in_one_line_and_never_aborts(tmp_path, port):
    """The issue's SIGABRT: the packed-pose broadcaster found no Crazyradio after the mocap source
    had started; the mocap library was torn down under its thread ("terminate called ...")."""
    cfg = _config(tmp_path, 'kind = "mock"', True, port)
    r = subprocess.run([sys.executable, "-m", "groundstation", "run", cfg], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "no Crazyradio found" in lines[0] and "udev rule" in lines[0], lines
    assert "Traceback" not in r.stderr and "terminate called" not in r.stderr


@pytest.mark.skipif(not _no_crazyradio(), reason="a Crazyradio is plugged in")
def test_a_station_without_a_crazyradio_names_the_driver_and_hint(tmp_path, port):
    from groundstation.app.config import load_config
    from groundstation.app.station import Station

    cfg = load_config(_config(tmp_path, 'kind = "mock"', False, port))
    st = Station(cfg, "hw", bus=False, record=False)
    try:
        with pytest.raises((DriverError, UserError)) as err:
            st.start(connect_timeout=10.0)
    finally:
        st.shutdown(land_timeout=0.5)
    assert str(err.value).startswith("cf1: cannot connect to radio://0/80/2M/E7E7E7E701: no Crazyradio found")
    assert not [t for t in threading.enumerate() if t.name.startswith("mocap-") and t.is_alive()]


def test_an_unreachable_uri_is_one_line_after_the_timeout(port):
    from drivers.crazyflie import CrazyflieDriver
    from drivers.radio import RadioConfig

    d = CrazyflieDriver("cf1", f"udp://127.0.0.1:{port}", RadioConfig(toc_cache="", pack_poses=False))
    t0 = time.monotonic()
    try:
        with pytest.raises(DriverError) as err:
            d.connect(timeout=1.5)
    finally:
        d.disconnect()
    assert time.monotonic() - t0 < 6.0
    text = str(err.value)
    assert "\n" not in text and text.startswith("cf1: ") and f"udp://127.0.0.1:{port}" in text, text
    assert "no answer" in text or "cannot connect" in text, text
