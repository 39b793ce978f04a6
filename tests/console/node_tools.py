"""Readers and clients this project did not write, run with node: `@mcap/core` (McapIndexedReader,
McapStreamReader: what the Foxglove app and Lichtblick use) and `@foxglove/ws-protocol`'s client.

The packages come from the npm registry (tests/console/mcap_js/package.json and its lock file),
installed once into tests/console/mcap_js/node_modules (git-ignored) by `npm ci`, under a file
lock so parallel test workers install once. Without node or npm the tests that need them skip.
"""
from __future__ import annotations

import fcntl
import json
import shutil
import subprocess
from pathlib import Path

import pytest

JS = Path(__file__).resolve().parent / "mcap_js"


def node_tools() -> Path:
    """The folder with node_modules installed; skips the test when node/npm cannot be had."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        pytest.skip("node and npm are not installed: the @mcap/core and ws-protocol checks need them")
    want = json.loads((JS / "package.json").read_text())["dependencies"]
    with open(JS / ".install.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not all(_installed(name) == version for name, version in want.items()):
            r = subprocess.run([npm, "ci", "--no-audit", "--no-fund", "--loglevel=error"], cwd=JS,
                               capture_output=True, text=True, timeout=300)
            if r.returncode != 0:
                pytest.skip(f"npm ci could not install {', '.join(want)}: {r.stderr.strip()[-300:]}")
    return JS


def _installed(name: str) -> str | None:
    p = JS / "node_modules" / name / "package.json"
    return json.loads(p.read_text())["version"] if p.exists() else None


def read_mcap(path: Path, mode: str) -> dict:
    """Read every message of `path` with @mcap/core (mode "indexed" or "stream", CRCs validated)."""
    folder = node_tools()
    r = subprocess.run(["node", str(folder / "read_mcap.mjs"), mode, str(path)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, f"@mcap/core {mode} reader failed on {path.name}: {r.stderr.strip()}"
    return json.loads(r.stdout)
