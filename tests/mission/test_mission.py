"""The full mission in fast simulation: every event served, drones never closer than 0.25 m,
event status on the bus at every change, the figure and the recording written."""
from __future__ import annotations

import re

import pytest

from groundstation.app.cli import main
from groundstation.bus import messages as m
from groundstation.recording.reader import read_messages


@pytest.mark.timeout(600)
def test_demo_mission_serves_every_event(tmp_path, port, capsys, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))  # coverage table cache in a fresh folder
    rc = main(["demo", "config/demo.toml", "--events", "5", "--listen", f"tcp/127.0.0.1:{port}",
               "--recording-dir", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0, out
    served = re.search(r"events (\d+): served (\d+), failed (\d+)", out)
    assert served and served.group(1) == "5" and served.group(2) == "5" and served.group(3) == "0", out
    sep = float(re.search(r"min separation ([0-9.]+) m", out).group(1))
    assert sep > 0.25, out
    assert re.search(r"waiting mean [0-9.]+ s, p95 [0-9.]+ s", out)
    rec = next(tmp_path.glob("*.mcap"))
    assert (tmp_path / f"{rec.stem}.png").stat().st_size > 10_000
    statuses: dict[str, list[str]] = {}
    for topic, _, payload in read_messages(rec):
        if topic.startswith("gs/events/"):
            ev = m.decode(m.EventStatus, payload)
            statuses.setdefault(ev.id, []).append(ev.status)
    assert len(statuses) == 5
    for seq in statuses.values():
        assert seq[0] == "queued" and seq[-1] == "done" and "in_service" in seq
    covers = [m.decode(m.Coverage, p) for t, _, p in read_messages(rec, {"gs/group/coverage"})]
    assert covers and len(covers[0].uavs) == 4
