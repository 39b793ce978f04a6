"""Recordings against readers this project did not write, recovery of a killed station's file, and
recording failures that never touch flight.

Independent readers: the `mcap` package's SeekingReader (summary, chunk indexes) and
NonSeekingReader (every record in order), both with CRC validation, and `@mcap/core`'s
McapIndexedReader (chunk and message indexes, summary CRC, chunk CRCs) and McapStreamReader
(installed from the npm registry, run with node: tests/console/node_tools.py).
"""
from __future__ import annotations

import contextlib
import errno
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import NonSeekingReader, SeekingReader

from groundstation.app.cli import main
from groundstation.app.config import BusSection, load_config
from groundstation.app.station import Station
from groundstation.bus import messages as m
from groundstation.bus.keys import Keys
from groundstation.bus.session import Bus
from groundstation.loop.statemachine import State
from groundstation.recording.reader import summarize
from groundstation.recording.recorder import McapRecorder, write_all
from tests.console.node_tools import read_mcap


def python_counts(path: Path, reader) -> dict[str, int]:
    counts: dict[str, int] = {}
    with open(path, "rb") as f:
        for _, channel, _ in reader(f, validate_crcs=True).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def assert_every_reader_reads(path: Path, indexed_only: bool = False) -> dict[str, int]:
    """Every message of the file, the same per topic, in each reader; the summary agrees."""
    seeking = python_counts(path, SeekingReader)
    with open(path, "rb") as f:
        summary = SeekingReader(f, validate_crcs=True).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == sum(seeking.values())
    assert summary.chunk_indexes and all(ci.message_index_offsets for ci in summary.chunk_indexes)
    js_indexed = read_mcap(path, "indexed")
    assert js_indexed["topics"] == seeking
    assert js_indexed["statistics"] == sum(seeking.values())
    if not indexed_only:
        assert python_counts(path, NonSeekingReader) == seeking
        assert read_mcap(path, "stream")["topics"] == seeking
    return seeking


@pytest.mark.timeout(300)
def test_demo_recording_reads_completely_in_every_reader(tmp_path, port, capsys):
    # chunks end on wall time: a short flush interval makes several of them however fast the host runs the demo
    cfg = tmp_path / "demo.toml"
    cfg.write_text(Path("config/demo.toml").read_text().replace("[recording]\n", "[recording]\nflush_interval = 0.05\n", 1))
    rc = main(["demo", str(cfg), "--events", "2", "--no-console", "--listen", f"tcp/127.0.0.1:{port}",
               "--recording-dir", str(tmp_path)])
    assert rc == 0, capsys.readouterr().out
    path = next(tmp_path.glob("*.mcap"))
    ours = summarize(path)
    assert not ours.truncated and ours.bad_chunks == 0
    counts = assert_every_reader_reads(path)
    assert counts == ours.counts
    assert counts["gs/drone/cf1/state"] > 1000 and counts["/drones/cf1/pose"] > 100  # bus and Foxglove view
    assert message_index_entries(path) == sum(counts.values())  # every message indexed, each entry right


def message_index_entries(path: Path) -> int:
    """Walk every chunk's MessageIndex records and check each entry names a Message record of that
    channel and log time at that offset of the uncompressed chunk, in time order; returns the entries."""
    import io
    import struct

    import zstandard
    from mcap.data_stream import ReadDataStream
    from mcap.records import MessageIndex

    n = 0
    with open(path, "rb") as f:
        chunks = SeekingReader(f).get_summary().chunk_indexes
        assert len(chunks) > 3
        for ci in chunks:
            f.seek(ci.chunk_start_offset + 9)
            body = f.read(ci.chunk_length - 9)
            size, _crc, clen = struct.unpack_from("<QII", body, 16)
            dlen, = struct.unpack_from("<Q", body, 32 + clen)
            data = zstandard.decompress(body[40 + clen:40 + clen + dlen], size)
            for cid, off in ci.message_index_offsets.items():
                f.seek(off)
                op, length = struct.unpack("<BQ", f.read(9))
                assert op == 0x07
                mi = MessageIndex.read(ReadDataStream(io.BytesIO(f.read(length))))
                assert mi.channel_id == cid and [t for t, _ in mi.records] == sorted(t for t, _ in mi.records)
                for t, o in mi.records:
                    op, _, ch, _, log_time = struct.unpack_from("<BQHIQ", data, o)
                    assert (op, ch, log_time) == (0x05, cid, t)
                    n += 1
    return n


def test_recorder_write_error_stops_recording_without_raising(tmp_path):
    """An injected writer that runs out of space: the loop-side calls never raise, the error is
    reported once through on_error, and the file holds what was written before it."""
    budget = {"left": 6000}

    def small_disk(fd: int, data) -> None:
        if len(data) > budget["left"]:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        budget["left"] -= len(data)
        write_all(fd, data)

    errors: list[str] = []
    rec = McapRecorder(tmp_path / "r.mcap", Keys("gs"), flush_interval=0.05, on_error=errors.append, write=small_disk)
    payload = m.encode(m.ClockStatus(t=1.0, tick_p99_ms=1.0))
    deadline = time.monotonic() + 10
    i = 0
    while not errors:
        assert time.monotonic() < deadline, "the full disk was never reported"
        rec.write_many(["gs/clock"] * 20, [payload] * 20, 10**18 + i * 10**7)  # never raises
        i += 1
        time.sleep(0.005)
    rec.write_many(["gs/clock"], [payload], 10**18 + i * 10**7)
    rec.close()
    rec.close()
    assert len(errors) == 1 and "No space left on device" in errors[0] and str(tmp_path) in errors[0]
    assert rec.failed == errors[0]
    s = summarize(tmp_path / "r.mcap")
    assert s.truncated and s.messages > 0  # what reached the disk reads (and `recover` can complete it)


KILL_CONFIG = """
[station]
rate = 100.0
[arena]
size = [4.0, 4.0]
resolution = 0.1
[bus]
listen = ["tcp/127.0.0.1:{port}"]
[recording]
folder = "{folder}"
[[drone]]
name = "cf1"
start = [0.5, 0.5, 0.0]
[[drone]]
name = "cf2"
start = [1.5, 0.5, 0.0]
"""


@pytest.mark.timeout(120)
def test_station_killed_mid_run_is_recovered_losing_at_most_half_a_second(tmp_path, port, capsys):
    cfg = tmp_path / "kill.toml"
    cfg.write_text(KILL_CONFIG.format(port=port, folder=tmp_path / "rec"))
    proc = subprocess.Popen([sys.executable, "-m", "groundstation", "run", str(cfg)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    heard: list[float] = []  # station times of cf1's states as a bus listener got them
    watcher = None
    try:
        line = proc.stdout.readline()
        assert "station running" in line, proc.stderr.read() if proc.poll() is not None else line
        watcher = Bus(BusSection(listen=[], connect=[f"tcp/127.0.0.1:{port}"]), listen=[])
        watcher.subscribe("gs/drone/cf1/state", lambda k, p: heard.append(m.decode(m.DroneState, p).t))
        time.sleep(2.5)
        os.killpg(proc.pid, signal.SIGKILL)  # the station and its telemetry process (a power cut)
        last_heard = max(heard)  # the station published at least this much before it died
        proc.wait(timeout=10)
    finally:
        if watcher is not None:
            watcher.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    src = next((tmp_path / "rec").glob("*.mcap"))
    s = summarize(src)
    assert s.truncated and s.messages > 0
    assert main(["info", str(src)]) == 0
    info = capsys.readouterr().out
    assert "truncated" in info and f"groundstation recover {src}" in info, info
    out = tmp_path / "whole.mcap"
    assert main(["recover", str(src), str(out)]) == 0
    said = capsys.readouterr().out
    assert f"wrote {out}: {s.messages} messages" in said and "lost the last" in said, said
    counts = assert_every_reader_reads(out)
    assert counts == s.counts
    with open(out, "rb") as f:
        kept = max(m.decode(m.DroneState, msg.data).t for _, _, msg in
                   SeekingReader(f, validate_crcs=True).iter_messages(topics=["gs/drone/cf1/state"]))
    lost = last_heard - kept
    assert len(heard) > 100 and lost <= 0.5, f"the recovered file ends {lost:.3f} s before the station's last state"
    assert main(["recover", str(src), str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "already exists" in err, err


@pytest.mark.timeout(120)
def test_a_killed_station_leaves_a_complete_recording_its_telemetry_process_closes_it(tmp_path, port):
    cfg = tmp_path / "kill.toml"
    cfg.write_text(KILL_CONFIG.format(port=port, folder=tmp_path / "rec"))
    proc = subprocess.Popen([sys.executable, "-m", "groundstation", "run", str(cfg)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert "station running" in proc.stdout.readline()
        children = [int(c) for c in Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()]
        assert children, "the station runs no telemetry process"
        time.sleep(1.5)
        os.kill(proc.pid, signal.SIGKILL)  # the station only
        proc.wait(timeout=10)
        end = time.monotonic() + 30
        while any(Path(f"/proc/{c}").exists() and "zombie" not in Path(f"/proc/{c}/status").read_text()
                  for c in children) and time.monotonic() < end:
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    src = next((tmp_path / "rec").glob("*.mcap"))
    s = summarize(src)
    assert not s.truncated and s.messages > 100, s  # summary and footer written by the telemetry process
    assert assert_every_reader_reads(src) == s.counts


@contextlib.contextmanager
def tiny_filesystem(where: Path, size_kb: int):
    """A real tmpfs of `size_kb` KiB mounted at `where` (root only: skipped elsewhere), unmounted after."""
    where.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(where)], capture_output=True,
                       text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here ({r.stderr.strip() or 'not root'}); the injected-ENOSPC test covers it")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True)


FULL_CONFIG = """
[station]
rate = 100.0
takeoff_height = 0.5
takeoff_speed = 0.5
[arena]
size = [4.0, 4.0]
resolution = 0.1
[bus]
listen = ["tcp/127.0.0.1:{port}"]
[recording]
folder = "{folder}"
flush_interval = 0.05
[[drone]]
name = "cf1"
start = [0.5, 0.5, 0.0]
[[drone]]
name = "cf2"
start = [2.0, 0.5, 0.0]
[[drone]]
name = "cf3"
start = [3.5, 0.5, 0.0]
"""


@pytest.mark.timeout(180)
def test_recording_disk_fills_mid_flight_and_the_fleet_flies_on(tmp_path, port):
    with tiny_filesystem(tmp_path / "tiny", 512) as tiny:
        cfg = load_config(_write(tmp_path / "full.toml", FULL_CONFIG.format(port=port, folder=tiny)))
        st = Station(cfg, "full.toml", listen=[f"tcp/127.0.0.1:{port}"], realtime=False)
        alerts: list[m.Alert] = []
        watcher = Bus(BusSection(listen=[], connect=[f"tcp/127.0.0.1:{port}"]), listen=[])
        watcher.subscribe("gs/alerts", lambda k, p: alerts.append(m.decode(m.Alert, p)))
        f = st.fleet
        try:
            st.start()
            for i in range(3):
                f.takeoff(i)
            st.run(lambda fl: all(s == State.HOVERING for s in fl.states), max_time=30)
            (tiny / "filler").write_bytes(b"\0" * (os.statvfs(tiny).f_bavail * os.statvfs(tiny).f_frsize - 48_000))
            f.goto(0, [1.0, 2.5, 0.8])
            f.goto(2, [3.0, 2.5, 0.6])
            st.run(lambda fl: st.outbox.recorder is None, max_time=60)  # the disk fills: recording stops
            ticks = f.tick_count
            st.run(lambda fl: any(a.kind == "recording_failed" for a in alerts)
                   and all(s == State.HOVERING for s in fl.states), max_time=60)
            assert f.tick_count > ticks  # the loop went on ticking, the goto legs were flown
            assert abs(st.backend.world.positions[0, 1] - 2.5) < 0.1 and abs(st.backend.world.positions[2, 1] - 2.5) < 0.1
            failed = [a for a in alerts if a.kind == "recording_failed"]
            assert len(failed) == 1 and failed[0].severity == "critical" and "No space left on device" in failed[0].text
            reply = st.fleet_command(m.Command(action="land"))  # lands under control, on command
            assert reply.ok, reply.message
            st.run(lambda fl: all(s == State.IDLE for s in fl.states), max_time=60)
            assert (st.backend.world.positions[:, 2] < 0.05).all()
            assert not any(a.kind in ("crash", "sim.crash", "estop") for a in alerts)
        finally:
            st.shutdown()
            watcher.close()
        rec = summarize(st.recording)
        assert rec.truncated and rec.messages > 0


def _write(p: Path, text: str) -> Path:
    p.write_text(text)
    return p


def test_check_and_run_refuse_an_unwritable_recording_folder(tmp_path, capsys):
    (tmp_path / "afile").write_text("not a folder")
    cfg = _write(tmp_path / "bad.toml", KILL_CONFIG.format(port=7, folder=tmp_path / "afile" / "rec"))
    for cmd in (["check", str(cfg)], ["run", str(cfg), "--duration", "1"]):
        assert main(cmd) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "recording.folder" in err and "afile is not a folder" in err, err
    import inspect

    from groundstation.app.commands import check
    quick = ["--no-timing"] if "--no-timing" in inspect.getsource(check.add_arguments) else []  # no loop timing here
    assert main(["check", str(_write(tmp_path / "ok.toml", KILL_CONFIG.format(port=7, folder=tmp_path / "new"))), *quick]) == 0
    assert not (tmp_path / "new").exists()  # check creates nothing


def test_info_into_a_closed_pipe_ends_quietly(tmp_path):
    rec = McapRecorder(tmp_path / "r.mcap", Keys("gs"))
    for k in range(300):
        rec.write(f"gs/drone/d{k}/state", b'{"type":"x"}', 10**18 + k)
    rec.close()
    r = subprocess.run(f"{sys.executable} -m groundstation info {tmp_path / 'r.mcap'} | head -2", shell=True,
                       capture_output=True, text=True, timeout=60)
    assert r.stdout.count("\n") == 2 and r.stderr == "", r.stderr


@pytest.mark.timeout(120)
def test_a_station_whose_loop_fails_lands_leaves_the_bus_and_exits_non_zero(tmp_path, port, monkeypatch, capsys):
    """The loop raises once while two drones hover: `run` lands them, withdraws gs/station/alive
    and exits 1 with one line."""
    from groundstation.loop.fleet import Fleet

    cfg = _write(tmp_path / "loop.toml", KILL_CONFIG.format(port=port, folder=tmp_path / "rec"))
    real_tick = Fleet.tick
    seen: dict = {}

    def tick(self):
        seen["fleet"] = self
        if not seen.get("failed") and all(s == State.HOVERING for s in self.states):
            seen["failed"] = True
            raise RuntimeError("injected loop failure")
        real_tick(self)

    monkeypatch.setattr(Fleet, "tick", tick)
    watcher = Bus(BusSection(listen=[], connect=[f"tcp/127.0.0.1:{port}"]), listen=[])
    tokens: list[str] = []
    try:
        def operator():
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                tokens[:] = [str(r.ok.key_expr) for r in watcher.session.liveliness().get("gs/station/alive", timeout=1.0)
                             if r.ok is not None]
                if tokens:
                    try:
                        if watcher.request("gs/fleet/cmd", m.Command(action="takeoff"), timeout=2.0).ok:
                            return
                    except Exception:
                        pass
                time.sleep(0.2)

        th = threading.Thread(target=operator, daemon=True)
        th.start()
        rc = main(["run", str(cfg), "--lockstep", "--duration", "120"])
        th.join(5)
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 1 and seen.get("failed")
        assert err[-1].startswith("groundstation run: error: the station loop stopped (RuntimeError: injected loop failure)")
        assert tokens == ["gs/station/alive"]  # it was alive ...
        left = [r for r in watcher.session.liveliness().get("gs/station/alive", timeout=1.0) if r.ok is not None]
        assert left == []  # ... and is no more
        assert all(s == State.IDLE for s in seen["fleet"].states)  # landed under control, not cut
    finally:
        watcher.close()
