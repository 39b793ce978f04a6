"""Shared fixtures: free loopback ports, bus sections that cannot clash, a tmp config writer, a probe
run in a fresh interpreter."""
from __future__ import annotations

import json
import socket
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import pytest


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fresh_probe(code: str, *args: str, timeout: float = 240) -> Any:
    """Run `code` in a fresh interpreter (nothing compiled or loaded yet) with `args` as sys.argv[1:];
    the JSON of its last line of output."""
    r = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.fixture
def port() -> int:
    return free_port()


@pytest.fixture
def write_toml(tmp_path: Path):
    def write(text: str, name: str = "cfg.toml") -> Path:
        p = tmp_path / name
        p.write_text(textwrap.dedent(text))
        return p
    return write
