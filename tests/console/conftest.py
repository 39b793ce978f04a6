"""Fixtures: headless Debian Chromium through Playwright, a station, a console bridged to it."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from groundstation.app.config import BusSection
from groundstation.bus.session import Bus
from groundstation.console import start_console
from groundstation.console.server import ConsoleOptions
from groundstation.control.config import GAIN_FIELDS
from tests.conftest import free_port
from tests.console.fake_station import FakeStation

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage"]
ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts" / "console"


@pytest.fixture(scope="module")
def browser():
    """Module scope on purpose: while Playwright's sync API runs, the main thread has a running
    asyncio loop, and other areas' tests that call asyncio.run() in the same worker would fail."""
    if not os.path.exists(CHROMIUM):
        pytest.skip(f"{CHROMIUM} is absent: run tests/console/install_chromium.sh (Debian package chromium)")
    from playwright.sync_api import sync_playwright
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True, timeout=30_000)
        yield b
        b.close()


@pytest.fixture
def station():
    s = FakeStation(free_port())
    yield s
    s.close()


@pytest.fixture
def console(station):
    """A console as a separate bus client (what `groundstation console` runs)."""
    bus = Bus(BusSection(listen=[], connect=[station.endpoint], prefix=station.keys.prefix), listen=[])
    server = start_console(bus, options=ConsoleOptions(gain_fields=GAIN_FIELDS))
    yield server
    server.close()
    bus.close()


@pytest.fixture
def page(browser, console):
    ctx = browser.new_context(viewport={"width": 1500, "height": 1000})
    pg = ctx.new_page()
    pg.set_default_timeout(10_000)
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(console.url)
    yield pg
    ctx.close()
    assert not errors, f"JavaScript errors on the page: {errors}"


@pytest.fixture
def artifacts() -> Path:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    return ARTIFACTS
