"""Shared fixtures: free loopback ports, bus sections that cannot clash, a tmp config writer."""
from __future__ import annotations

import socket
import textwrap
from pathlib import Path

import pytest


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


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
