"""End to end in headless Chromium: page -> WebSocket -> console -> Zenoh -> station and back."""
from __future__ import annotations

import time

import pytest

pytestmark = pytest.mark.browser


def wait_until(cond, timeout: float = 5.0, what: str = "condition") -> None:
    t0 = time.monotonic()
    while not cond():
        assert time.monotonic() - t0 < timeout, f"timed out after {timeout} s waiting for {what}"
        time.sleep(0.02)


def row(page, name: str):
    return page.locator(f'#fleet tr[data-drone="{name}"]:not(.gains)')


def state_of(page, name: str) -> str:
    return row(page, name).locator("td.state").inner_text()


def wait_state(page, name: str, state: str, timeout: float = 5.0) -> None:
    page.wait_for_function(
        f"""() => {{ const td = document.querySelector('#fleet tr[data-drone="{name}"]:not(.gains) td.state');
                    return td && td.textContent === "{state}"; }}""", timeout=timeout * 1000)


def reply_text(page) -> str:
    return page.locator("#last-reply").inner_text()


def wait_reply(page, contains: str, timeout: float = 5.0) -> str:
    """The reply/alert log line containing `contains` (replies may arrive in any order)."""
    js = f"""() => [...document.querySelectorAll('#log li')].some(li => li.textContent.includes({contains!r}))"""
    try:
        page.wait_for_function(js, timeout=timeout * 1000)
    except Exception:
        raise AssertionError(f"no reply containing {contains!r} within {timeout} s; log: "
                             f"{page.locator('#log').inner_text()!r}") from None
    return page.evaluate(f"""() => [...document.querySelectorAll('#log li')].map(li => li.textContent)
                               .find(t => t.includes({contains!r}))""")


def click_world(page, x: float, y: float) -> None:
    px, py = page.evaluate(f"() => window.consoleMap.toPx({x}, {y})")
    box = page.locator("#map").bounding_box()
    w = page.evaluate("() => document.getElementById('map').width")
    s = box["width"] / w
    page.mouse.click(box["x"] + px * s, box["y"] + py * s)


def pixel(page, x: float, y: float) -> list[int]:
    """RGBA of the map canvas at world point (x, y)."""
    return page.evaluate(f"""() => {{ const [px, py] = window.consoleMap.toPx({x}, {y});
        return Array.from(document.getElementById('map').getContext('2d').getImageData(Math.round(px), Math.round(py), 1, 1).data); }}""")


def test_console_loads_and_lists_every_drone(page, station):
    page.wait_for_selector('#fleet tr[data-drone="cf3"]')
    assert page.locator("#conn").inner_text() == "connected"
    names = page.locator("#fleet tr[data-drone]:not(.gains)").evaluate_all("rs => rs.map(r => r.dataset.drone)")
    assert names == ["cf1", "cf2", "cf3"]
    wait_state(page, "cf2", "idle")
    r = row(page, "cf2")
    assert r.locator("td.ids .uri").inner_text() == "radio://0/80/2M/E7E7E7E702"
    assert r.locator("td.ids .body").inner_text() == "body2"
    assert r.locator("td.battery").inner_text().endswith(" V")
    assert r.locator("td.link").inner_text() == "97 %"
    assert r.locator("td.age").inner_text() == "10 ms"
    # the map got the arena and the regions; every gain field has an input
    page.wait_for_function("() => window.consoleMap.arena && window.consoleMap.regionLayers.z1")
    assert page.evaluate("() => window.consoleMap.arena.obstacles.length") == 1
    # Z^1 shading: cf1 owns x < 1.33 m (blue #1e88e5), cf3 owns x > 2.67 m (green #43a047)
    page.wait_for_timeout(200)
    blue, green = (pixel(page, 0.3, 3.0), pixel(page, 3.7, 3.0))
    assert blue[2] - blue[0] > 20 and green[1] - green[0] > 8 and green[1] > green[2], (blue, green)
    assert pixel(page, 1.85, 2.15)[:3] == [74, 80, 92]  # the obstacle (#4a505c)
    assert page.locator('tr.gains[data-drone="cf1"] input[data-gain]').count() >= 10


def test_takeoff_changes_state_and_land_returns_to_idle(page, station):
    page.wait_for_selector('#fleet tr[data-drone="cf1"]')
    row(page, "cf1").locator('button[data-action="takeoff"]').click()
    assert "ok: cf1 taking off" in wait_reply(page, "taking off")
    wait_state(page, "cf1", "hovering", timeout=5)
    assert station.state[0] == "hovering" and abs(station.pos[0, 2] - 0.5) < 1e-6
    assert [c.action for n, c in station.commands] == ["takeoff"]
    row(page, "cf1").locator('button[data-action="land"]').click()
    wait_reply(page, "landing")
    wait_state(page, "cf1", "idle", timeout=5)


def test_refused_command_shows_the_error_text(page, station):
    page.wait_for_selector('#fleet tr[data-drone="cf2"]')
    r = row(page, "cf2")
    r.locator("input.goto-x").fill("1")
    r.locator("input.goto-y").fill("1")
    r.locator("input.goto-z").fill("0.5")
    r.locator('button[data-action="goto"]').click()
    text = wait_reply(page, "refused")
    assert "cannot goto while idle (take off first)" in text
    assert "err" in page.locator("#last-reply").get_attribute("class")


def test_gains_are_sent_with_one_button(page, station):
    page.wait_for_selector('#fleet tr[data-drone="cf1"]')
    row(page, "cf1").locator('button[data-action="gains-toggle"]').click()
    g = page.locator('tr.gains[data-drone="cf1"]')
    g.locator('input[data-gain="pos_kp_xy"]').fill("2.5")
    g.locator('input[data-gain="vel_kp_xy"]').fill("7")
    g.locator('button[data-action="gains"]').click()
    wait_reply(page, "gains set")
    assert station.gains["cf1"] == {"pos_kp_xy": 2.5, "vel_kp_xy": 7.0}
    sent = [c for n, c in station.commands if c.action == "gains"]
    assert len(sent) == 1 and sent[0].gains == {"pos_kp_xy": 2.5, "vel_kp_xy": 7.0}


def test_click_on_map_creates_an_event(page, station):
    page.wait_for_function("() => window.consoleMap.arena")
    page.fill("#event-m", "2")
    page.fill("#event-service", "7.5")
    click_world(page, 1.0, 3.0)
    wait_reply(page, "event e1 queued")
    assert len(station.event_requests) == 1
    req = station.event_requests[0]
    assert req.m == 2 and req.service == 7.5
    assert abs(req.position[0] - 1.0) < 0.03 and abs(req.position[1] - 3.0) < 0.03 and len(req.position) == 2
    # the station's EventStatus comes back over the bus into the events table and the map
    page.wait_for_selector('#events tr[data-event="e1"]')
    assert "queued" in page.locator('#events tr[data-event="e1"]').inner_text()
    # a click outside the arena sends nothing
    click_world(page, -0.5, 1.0)
    time.sleep(0.3)
    assert len(station.event_requests) == 1


def test_group_and_recording_buttons_send_fleet_commands(page, station):
    page.wait_for_selector('#fleet tr[data-drone="cf1"]')
    page.click("#group-pause")
    wait_reply(page, "group system paused")
    page.wait_for_function("() => document.getElementById('group-state').textContent === 'paused'")
    assert station.group_enabled is False
    page.click("#rec-start")
    wait_reply(page, "recording to")
    assert station.recording is True
    page.click("#rec-stop")
    wait_reply(page, "recording stopped")
    fleet = [(c.action, c.args) for n, c in station.commands if n == "fleet"]
    assert fleet == [("group", {"enabled": False}), ("recording", {"on": True}), ("recording", {"on": False})]


def test_emergency_stop_all_stops_everything(page, station, artifacts):
    page.wait_for_selector('#fleet tr[data-drone="cf3"]')
    for name in ("cf1", "cf2", "cf3"):
        row(page, name).locator('button[data-action="takeoff"]').click()
    for name in ("cf1", "cf2", "cf3"):
        wait_state(page, name, "hovering")
    click_world(page, 3.0, 3.0)
    page.wait_for_selector('#events tr[data-event="e1"]')
    time.sleep(0.3)
    page.screenshot(path=str(artifacts / "console-hovering.png"), full_page=True)
    t0 = time.monotonic()
    page.click("#estop-all")
    assert "all 3 drones stopped" in wait_reply(page, "all 3 drones stopped", timeout=3)
    latency = time.monotonic() - t0
    assert latency < 1.0, f"estop round trip took {latency:.2f} s"
    assert station.state == ["emergency"] * 3
    for name in ("cf1", "cf2", "cf3"):
        wait_state(page, name, "emergency", timeout=2)
    wait_until(lambda: (station.pos[:, 2] == 0).all(), 3.0, "drones on the floor")
    page.screenshot(path=str(artifacts / "console-estop.png"), full_page=True)
    page.click('nav .tab[data-view="plots"]')
    assert page.locator("#estop-all").is_visible()  # reachable from every view
    time.sleep(0.3)
    page.screenshot(path=str(artifacts / "console-plots.png"), full_page=True)
    # live plots: each drone's line is drawn in its colour on both canvases
    count = """(id, rgb) => { const c = document.getElementById(id); const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
                 let n = 0; for (let i = 0; i < d.length; i += 4) if (Math.abs(d[i] - rgb[0]) + Math.abs(d[i+1] - rgb[1]) + Math.abs(d[i+2] - rgb[2]) < 60) n++;
                 return n; }"""
    for plot in ("plot-xte", "plot-battery"):
        for rgb in ([30, 136, 229], [229, 57, 53], [67, 160, 71]):  # cf1, cf2, cf3
            assert page.evaluate(f"([id, rgb]) => ({count})(id, rgb)", [plot, rgb]) > 30, (plot, rgb)
    assert (artifacts / "console-estop.png").stat().st_size > 10_000
