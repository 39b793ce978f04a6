"""End to end against the real sim station (realtime lockstep sim, group system): browser -> console -> station."""
from __future__ import annotations

import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from groundstation.app.config import BusSection, load_config
from groundstation.bus.regions import ArenaPublisher
from groundstation.bus.session import Bus
from groundstation.console import start_console
from groundstation.console.server import ConsoleOptions
from groundstation.control.config import GAIN_FIELDS
from tests.conftest import free_port
from tests.console.test_browser import click_world, row, wait_reply, wait_state

pytestmark = pytest.mark.browser

CONFIG = """
[station]
rate = 100.0
seed = 3
takeoff_height = 0.5
takeoff_speed = 0.5

[arena]
size = [4.0, 4.0]
resolution = 0.1

[[arena.obstacle]]
min = [1.8, 1.8]
max = [2.2, 2.2]

[[drone]]
name = "cf1"
start = [0.5, 0.5, 0.0]

[[drone]]
name = "cf2"
start = [3.5, 0.5, 0.0]

[[drone]]
name = "cf3"
start = [2.0, 3.5, 0.0]

[mocap]
kind = "sim"

[recording]
enabled = false
folder = "{rec}"

[mission]
event_count = 0
service_time = 1.0
coverage_restarts = 1
coverage_cache = "{cache}"

[mission.planner]
altitude = 0.5
"""


def warm_up(cfg, where: str) -> None:
    """Fly one take-off and landing in a lockstep station without a bus first: numba compiles the
    path-following code on first use (seconds on a loaded machine, more than the station's 2 s
    command timeout), and the real-time station in the test must answer its first take-off at once."""
    from groundstation.app.station import Station
    from groundstation.loop.statemachine import State

    s = Station(cfg, where, bus=False, record=False, realtime=False)
    try:
        s.start()
        s.fleet.takeoff(0)
        s.run(lambda f: f.states[0] == State.HOVERING, max_time=20)
        s.fleet.land(0)
        s.run(lambda f: f.states[0] == State.IDLE, max_time=20)
    finally:
        s.shutdown(land_timeout=1.0)


@pytest.fixture
def sim_station(tmp_path):
    from groundstation.app.station import Station

    path = tmp_path / "station.toml"
    path.write_text(textwrap.dedent(CONFIG.format(cache=tmp_path / "coverage", rec=tmp_path / "rec")))
    cfg = load_config(path)
    warm_up(cfg, str(path))
    ep = f"tcp/127.0.0.1:{free_port()}"
    station = Station(cfg, str(path), listen=[ep], record=False, realtime=True)
    station.endpoint = ep
    station.start()
    station.enable_group_system(False, progress=False)  # builds the coverage table; the page enables it
    station.fleet.listeners.append(ArenaPublisher(cfg, station.outbox))  # until the core publishes it
    stop = threading.Event()
    errors: list[BaseException] = []

    def loop() -> None:
        try:
            station.run(lambda f: stop.is_set())
        except BaseException as exc:  # surfaced in the teardown
            errors.append(exc)

    th = threading.Thread(target=loop, daemon=True)
    th.start()
    yield station
    stop.set()
    th.join(timeout=10)
    for i in range(len(station.fleet.names)):  # motors off: nothing left to land slowly in real time
        station.fleet.estop(i)
    station.shutdown(land_timeout=2.0)
    assert not errors, errors


@pytest.fixture
def sim_page(browser, sim_station):
    bus = Bus(BusSection(listen=[], connect=[sim_station.endpoint], prefix="gs"), listen=[])
    server = start_console(bus, options=ConsoleOptions(gain_fields=GAIN_FIELDS))
    ctx = browser.new_context(viewport={"width": 1500, "height": 1000})
    pg = ctx.new_page()
    pg.set_default_timeout(15_000)
    js_errors: list[str] = []
    pg.on("pageerror", lambda e: js_errors.append(str(e)))
    pg.goto(server.url)
    yield pg
    ctx.close()
    server.close()
    bus.close()
    assert not js_errors, js_errors


def test_real_station_takeoff_event_served_and_estop(sim_page, sim_station, artifacts):
    page, st = sim_page, sim_station
    page.wait_for_selector('#fleet tr[data-drone="cf3"]')
    names = page.locator("#fleet tr[data-drone]:not(.gains)").evaluate_all("rs => rs.map(r => r.dataset.drone)")
    assert names == ["cf1", "cf2", "cf3"]
    wait_state(page, "cf1", "idle")
    # take-off makes the state change (the station's state machine, through the sim)
    for name in names:
        row(page, name).locator('button[data-action="takeoff"]').click()
    wait_reply(page, "cf3 taking off")
    for name in names:
        wait_state(page, name, "hovering", timeout=10)
    z = st.backend.world.positions[:, 2]
    assert np.all(np.abs(z - 0.5) < 0.1), z
    # controller gains edited and sent with one button reach the station's controller
    row(page, "cf2").locator('button[data-action="gains-toggle"]').click()
    page.locator('tr.gains[data-drone="cf2"] input[data-gain="pos_kp_xy"]').fill("2.5")
    page.locator('tr.gains[data-drone="cf2"] button[data-action="gains"]').click()
    assert "ok: cf2 gains set" in wait_reply(page, "gains set")
    assert st.fleet.controller.gains(1).pos_kp_xy == 2.5
    # enable the group system, then a click on the map creates an event that the station serves
    page.click("#group-enable")
    wait_reply(page, "group system enabled")
    page.wait_for_function("() => window.consoleMap.arena")
    page.fill("#event-m", "1")
    page.fill("#event-service", "1")
    click_world(page, 1.0, 3.0)
    text = wait_reply(page, "queued")
    assert "ok" in text
    page.wait_for_function("""() => Object.values(window.consoleState.events).some(e => e.status === "done")""",
                           timeout=25_000)
    ev = [e for e in page.evaluate("() => Object.values(window.consoleState.events)") if e["status"] == "done"][0]
    assert abs(ev["position"][0] - 1.0) < 0.05 and abs(ev["position"][1] - 3.0) < 0.05
    assert len(ev["uavs"]) == 1 and ev["waiting_time"] > 0
    page.screenshot(path=str(artifacts / "console-station.png"), full_page=True)
    # start and stop recording from the page: the station writes an MCAP file
    page.click("#rec-start")
    wait_reply(page, "recording to")
    time.sleep(0.5)
    page.click("#rec-stop")
    wait_reply(page, "recording stopped")
    files = list(Path(st.cfg.recording.folder).glob("*.mcap"))
    assert len(files) == 1 and files[0].stat().st_size > 1000
    # emergency stop lands/stops everything: motors off within one control tick of the command
    t_sim = st.clock.now()
    page.click("#estop-all")
    wait_reply(page, "all 3 drones stopped", timeout=3)
    assert [s.value for s in st.fleet.states] == ["emergency"] * 3
    for name in names:
        wait_state(page, name, "emergency", timeout=3)
    alerts = [a for a in st.fleet.alerts if a.kind == "estop"]
    assert len(alerts) == 3 and max(a.t for a in alerts) - t_sim < 0.5  # applied at the station's next tick
    t0 = time.monotonic()
    while np.any(st.backend.world.positions[:, 2] > 0.05):
        assert time.monotonic() - t0 < 5, f"drones still in the air: {st.backend.world.positions[:, 2]}"
        time.sleep(0.05)
    page.screenshot(path=str(artifacts / "console-station-estop.png"), full_page=True)
