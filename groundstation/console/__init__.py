"""Operator console: a Zenoh <-> WebSocket bridge and the page it serves (no build step).

`start_console(bus, host="127.0.0.1", port=0) -> ConsoleServer` (`.url`, `.close()`).
"""
from groundstation.console.server import ConsoleOptions, ConsoleServer, build_request, start_console

__all__ = ["ConsoleOptions", "ConsoleServer", "build_request", "start_console"]
