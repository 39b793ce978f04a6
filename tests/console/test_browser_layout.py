"""The console at laptop sizes in headless Chromium: every control of every drone of the demo on the
first screen with no sideways scrolling, the stop-all button always visible, alerts styled by
severity, the recording state shown, plots with a time axis and the last minute on load."""
from __future__ import annotations

import time
from pathlib import Path

import pytest

from groundstation.app.config import BusSection, load_config
from groundstation.bus import messages as m
from groundstation.bus.session import Bus
from groundstation.console import start_console
from groundstation.console.server import ConsoleOptions
from groundstation.control.config import GAIN_FIELDS
from tests.conftest import free_port
from tests.console.fake_station import FakeStation

pytestmark = pytest.mark.browser

DEMO = [d.name for d in load_config(Path(__file__).resolve().parents[2] / "config" / "demo.toml").drones]
SIZES = [(1280, 800), (1400, 900)]

# per drone: every element a person acts on, with its bounding box and what is drawn at its centre
CONTROLS_JS = """() => {
  const out = [];
  for (const tr of document.querySelectorAll('#fleet tr[data-drone]:not(.gains)')) {
    for (const e of tr.querySelectorAll('button, input, td.name')) {
      const r = e.getBoundingClientRect();
      const hit = document.elementFromPoint(r.left + r.width / 2, r.top + r.height / 2);
      out.push({drone: tr.dataset.drone, what: e.dataset.action || e.className || e.tagName,
                left: r.left, right: r.right, top: r.top, bottom: r.bottom, on_top: hit === e || e.contains(hit)});
    }
  }
  return out;
}"""


@pytest.fixture(scope="module")
def demo_station():
    """The demo's drones (config/demo.toml) as a stand-in station, and a console bridged to it."""
    st = FakeStation(free_port(), names=tuple(DEMO))
    bus = Bus(BusSection(listen=[], connect=[st.endpoint], prefix="gs"), listen=[])
    server = start_console(bus, options=ConsoleOptions(gain_fields=GAIN_FIELDS))
    yield st, server
    server.close()
    bus.close()
    st.close()


def open_page(browser, url: str, size: tuple[int, int]):
    ctx = browser.new_context(viewport={"width": size[0], "height": size[1]})
    pg = ctx.new_page()
    pg.set_default_timeout(10_000)
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(url)
    pg.wait_for_selector(f'#fleet tr[data-drone="{DEMO[-1]}"]')
    pg.wait_for_function(f"() => document.querySelector('#fleet tr[data-drone=\"{DEMO[-1]}\"] td.state').textContent")
    return ctx, pg, errors


@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
def test_every_drone_control_fits_and_stop_all_stays_visible(browser, demo_station, artifacts, size):
    st, server = demo_station
    w, h = size
    ctx, pg, errors = open_page(browser, server.url, size)
    try:
        assert pg.evaluate("() => document.documentElement.scrollWidth") <= w  # no sideways scrolling at all
        controls = pg.evaluate(CONTROLS_JS)
        per_drone = {d: [c for c in controls if c["drone"] == d] for d in DEMO}
        for d, cs in per_drone.items():
            kinds = {c["what"] for c in cs}
            assert {"takeoff", "land", "goto", "estop", "gains-toggle"} <= kinds, (d, kinds)
            assert sum(1 for c in cs if c["what"].startswith("goto-")) == 3, (d, kinds)
        off = [c for c in controls if c["left"] < 0 or c["right"] > w or c["top"] < 0 or c["bottom"] > h or not c["on_top"]]
        assert not off, f"controls off-screen or covered at {w}x{h}: {off}"
        # the map and the fleet table side by side, not one below the other
        m_box, f_box = pg.locator("#map").bounding_box(), pg.locator("#fleet").bounding_box()
        assert f_box["x"] >= m_box["x"] + m_box["width"] and f_box["y"] < m_box["y"] + m_box["height"]
        pg.screenshot(path=str(artifacts / f"console-{w}x{h}.png"))
        # stop-all visible wherever the page is scrolled, and on the plots view
        stop = pg.locator("#estop-all")
        pg.evaluate("() => window.scrollTo(0, document.body.scrollHeight)")
        box = stop.bounding_box()
        assert stop.is_visible() and 0 <= box["y"] and box["y"] + box["height"] <= h and box["x"] + box["width"] <= w
        pg.click('nav .tab[data-view="plots"]')
        box = stop.bounding_box()
        assert stop.is_visible() and box["x"] + box["width"] <= w
        assert pg.evaluate("() => document.documentElement.scrollWidth") <= w
        pg.screenshot(path=str(artifacts / f"console-plots-{w}x{h}.png"))
    finally:
        ctx.close()
    assert not errors, errors


def test_alerts_by_severity_and_the_recording_state(browser, demo_station):
    st, server = demo_station
    ctx, pg, errors = open_page(browser, server.url, SIZES[0])
    try:
        assert pg.locator("#rec-state").inner_text() == "unknown"
        for sev, kind in (("info", "sim.thrust_unlocked"), ("warning", "battery_low"), ("critical", "crash_detected")):
            st.bus.put(st.keys.alerts, m.Alert(t=st.t, drone="cf2", kind=kind, text=f"a {sev} alert", severity=sev))
        pg.wait_for_selector("#log li.alert-critical")
        style = pg.evaluate("""() => Object.fromEntries(['info', 'warning', 'critical'].map(s => {
            const li = document.querySelector(`#log li.alert-${s}`); const cs = getComputedStyle(li);
            return [s, [li.textContent, cs.color, cs.backgroundColor, cs.fontWeight]]; }))""")
        assert "a critical alert" in style["critical"][0] and "crash_detected" in style["critical"][0]
        assert len({tuple(v[1:]) for v in style.values()}) == 3, style  # three different looks
        assert style["critical"][2] != "rgba(0, 0, 0, 0)" and int(style["critical"][3]) >= 700  # red block, bold
        assert int(style["info"][3]) < 600  # info stays quiet
        st.bus.put(st.keys.alerts, m.Alert(t=st.t, drone="", kind="recording_started", text="recording to /r/run.mcap",
                                           severity="info"))
        pg.wait_for_function("() => document.getElementById('rec-state').textContent === '● on'")
        assert pg.locator("#rec-state").get_attribute("title") == "recording to /r/run.mcap"
        st.bus.put(st.keys.alerts, m.Alert(t=st.t, drone="", kind="recording_failed", text="No space left on device",
                                           severity="critical"))
        pg.wait_for_function("() => document.getElementById('rec-state').textContent === 'FAILED'")
    finally:
        ctx.close()
    # a browser opened later learns the recording state from the console at once
    ctx, pg, errors2 = open_page(browser, server.url, SIZES[1])
    try:
        pg.wait_for_function("() => document.getElementById('rec-state').textContent === 'FAILED'")
        assert pg.locator("#log li.alert-critical").count() >= 2  # the recent alerts, not the replayed state twice
    finally:
        ctx.close()
    assert not errors and not errors2, errors + errors2


def test_plots_have_a_time_axis_and_the_last_minute_on_load(browser, demo_station):
    st, server = demo_station
    while st.t < 4.0:  # some history before the page exists
        time.sleep(0.1)
    ctx, pg, errors = open_page(browser, server.url, SIZES[1])
    try:
        t_open = st.t
        pg.click('nav .tab[data-view="plots"]')
        pg.wait_for_function("() => window.consolePlots.xte.lastAxis")
        hist = pg.evaluate(f"() => window.consoleState.drones['{DEMO[0]}'].hist.t")
        assert hist[0] <= min(1.0, t_open - 3.0), (hist[:3], t_open)  # from before the page loaded (the relay's minute)
        assert hist == sorted(hist) and len(set(hist)) == len(hist)
        axis = pg.evaluate("() => window.consolePlots.xte.lastAxis")
        assert axis["span"] >= 10 and axis["t1"] >= t_open - 0.5 and axis["step"] in (1, 2, 5, 10)
        # tick labels are drawn under the plot area: dark pixels in the band below it
        dark = pg.evaluate("""() => { const c = document.getElementById('plot-xte'); const g = c.getContext('2d');
            const d = g.getImageData(56, c.height - 30, c.width - 66, 14).data; let n = 0;
            for (let i = 0; i < d.length; i += 4) if (d[i + 3] > 0 && d[i] < 140) n++; return n; }""")
        assert dark > 30
    finally:
        ctx.close()
    assert not errors, errors
