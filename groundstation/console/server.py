"""The operator console: HTTP (static page) and WebSocket on one port, bridged to the Zenoh bus.

`start_console(bus, host="127.0.0.1", port=0) -> ConsoleServer` runs the server in its own
thread with its own asyncio loop and returns once it listens (`.url`, `.close()`).
Bus -> browser: a `Relay` (throttled, bounded, never blocking the zenoh thread).
Browser -> bus: every action becomes the same request the CLI sends (`Bus.request` to
`<prefix>/drone/<name>/cmd` or `<prefix>/fleet/cmd` with a `Command`, or
`<prefix>/events/new` with an `EventRequest`); the reply (ok or error text) goes back to
the browser that asked. Cross-site pages cannot drive it: a WebSocket whose Origin is not
this server's own host is refused.
"""
from __future__ import annotations

import asyncio
import json
import logging
import re
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from importlib import resources
from typing import Any
from urllib.parse import urlsplit

from websockets.asyncio.server import ServerConnection, serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response

from groundstation.bus import messages as msg
from groundstation.console.relay import Relay, frame
from groundstation.core.errors import UserError

log = logging.getLogger(__name__)

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")  # as config.DroneSection: no key-expression wildcards
STATIC = {"/": ("index.html", "text/html; charset=utf-8"),
          "/index.html": ("index.html", "text/html; charset=utf-8"),
          "/console.js": ("console.js", "text/javascript; charset=utf-8"),
          "/plots.js": ("plots.js", "text/javascript; charset=utf-8"),
          "/map.js": ("map.js", "text/javascript; charset=utf-8"),
          "/console.css": ("console.css", "text/css; charset=utf-8")}


@dataclass
class ConsoleOptions:
    rate: float = 20.0  # Hz: browser update rate (pose/state per drone at most this often)
    ring_size: int = 2000  # events buffered per browser before the oldest are dropped
    request_timeout: float = 3.0  # s, bus request timeout for every action
    gain_fields: tuple[str, ...] = ()  # the gains the Gains form offers (control.config.GAIN_FIELDS)


def build_request(data: dict[str, Any], prefix: str) -> tuple[str, Any]:
    """Browser action -> (bus key, message) exactly as the CLI would send it; UserError if bad."""
    op = data.get("op")
    if op == "cmd":
        target = data.get("target")
        if not isinstance(target, str) or not (target == "fleet" or _NAME.match(target)):
            raise UserError(f"target {target!r}: expected 'fleet' or a drone name")
        command = msg.decode(msg.Command, json.dumps(data.get("command", {})), where="command")
        key = f"{prefix}/fleet/cmd" if target == "fleet" else f"{prefix}/drone/{target}/cmd"
        return key, command
    if op == "event":
        request = msg.decode(msg.EventRequest, json.dumps(data.get("request", {})), where="event")
        if not msg.finite(request.position):
            raise UserError("event: position must be finite numbers")
        return f"{prefix}/events/new", request
    raise UserError(f"unknown operation {op!r} (cmd, event)")


class ConsoleServer:
    """A running console; `url` to open, `close()` to stop (idempotent)."""

    def __init__(self, bus: Any, host: str, port: int, options: ConsoleOptions | None = None,
                 subscribe: bool = True) -> None:
        self.bus = bus
        self.prefix = bus.keys.prefix
        self.options = options or ConsoleOptions()
        self.relay = Relay(self.prefix, self.options.ring_size)
        self.host = host
        self._requested_port = port
        self.port = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: Any = None
        self._stopped: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._pool = ThreadPoolExecutor(max_workers=4, thread_name_prefix="console-req")
        self._thread = threading.Thread(target=self._run, name="console", daemon=True)
        self._closed = False
        self._sub = bus.subscribe(f"{self.prefix}/**", self.relay.feed) if subscribe else None
        self.info = json.dumps({"prefix": self.prefix, "gains": list(self.options.gain_fields),
                                "rate": self.options.rate}).encode()

    # ---- public -------------------------------------------------------------------------------
    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    def feed(self, key: str, payload: bytes) -> None:
        """In-process tap (e.g. `Outbox.taps`), for use with `subscribe=False`."""
        self.relay.feed(key, payload)

    def start(self, timeout: float = 10.0) -> "ConsoleServer":
        self._thread.start()
        if not self._ready.wait(timeout):
            raise UserError(f"console: server did not start within {timeout:g} s")
        if self._error is not None:
            self._undeclare()
            raise UserError(f"console: cannot listen on {self.host}:{self._requested_port} ({self._error})")
        return self

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._loop is not None and self._stopped is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._stopped.set)
            self._thread.join(timeout=10.0)
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._undeclare()

    def _undeclare(self) -> None:
        if self._sub is not None:
            try:
                self._sub.undeclare()
            except Exception:
                pass
            self._sub = None

    def __enter__(self) -> "ConsoleServer":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ---- server thread ------------------------------------------------------------------------
    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:  # surfaced by start()
            self._error = exc
            self._ready.set()

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stopped = asyncio.Event()
        async with serve(self._handle, self.host, self._requested_port, process_request=self._http,
                         compression=None, max_size=64 * 1024, ping_interval=20, ping_timeout=20) as server:
            self._server = server
            self.port = next(iter(server.sockets)).getsockname()[1]
            self._ready.set()
            await self._stopped.wait()

    # ---- HTTP ---------------------------------------------------------------------------------
    def _http(self, connection: ServerConnection, request: Request) -> Response | None:
        path = request.path.split("?", 1)[0]
        if path == "/ws":
            origin = request.headers.get("Origin")
            host = request.headers.get("Host", "")
            if origin is not None and urlsplit(origin).netloc != host:
                return connection.respond(403, f"cross-origin WebSocket from {origin} refused\n")
            return None
        if path == "/api/info":
            return _response(200, "application/json", self.info)
        entry = STATIC.get(path)
        if entry is None:
            return connection.respond(404, "not found\n")
        body = resources.files("groundstation.console").joinpath(entry[0]).read_bytes()  # package data (pyproject)
        return _response(200, entry[1], body)

    # ---- WebSocket ----------------------------------------------------------------------------
    async def _handle(self, ws: ServerConnection) -> None:
        client = self.relay.add_client()
        sender = asyncio.create_task(self._send_loop(ws, client))
        answers: set[asyncio.Task] = set()  # keep references: the loop holds tasks only weakly
        try:
            async for raw in ws:
                if len(answers) >= 32:
                    await ws.send(json.dumps({"reply": None, "ok": False, "message": "too many requests in flight", "data": {}}))
                    continue
                task = asyncio.create_task(self._answer(ws, raw))
                answers.add(task)
                task.add_done_callback(answers.discard)
        except ConnectionClosed:
            pass
        finally:
            sender.cancel()
            self.relay.remove_client(client)

    async def _send_loop(self, ws: ServerConnection, client: Any) -> None:
        period = 1.0 / self.options.rate
        try:
            while True:
                items = self.relay.collect(client)
                if items:
                    await ws.send(frame(items))
                await asyncio.sleep(period)
        except (ConnectionClosed, asyncio.CancelledError):
            pass

    async def _answer(self, ws: ServerConnection, raw: str | bytes) -> None:
        req_id = None
        try:
            data = json.loads(raw)
            if not isinstance(data, dict):
                raise UserError("expected a JSON object")
            req_id = data.get("id")
            key, message = build_request(data, self.prefix)
            loop = asyncio.get_running_loop()
            reply = await loop.run_in_executor(self._pool, self._request, key, message)
            out = {"reply": req_id, "ok": reply.ok, "message": reply.message, "data": reply.data, "key": key}
        except UserError as exc:
            out = {"reply": req_id, "ok": False, "message": str(exc), "data": {}}
        except ValueError as exc:
            out = {"reply": req_id, "ok": False, "message": f"not JSON: {exc}", "data": {}}
        try:
            await ws.send(json.dumps(out))
        except ConnectionClosed:
            pass

    def _request(self, key: str, message: Any) -> msg.Reply:
        try:
            return self.bus.request(key, message, timeout=self.options.request_timeout)
        except UserError as exc:
            return msg.Reply(ok=False, message=str(exc))


def _response(status: int, content_type: str, body: bytes) -> Response:
    headers = Headers([("Content-Type", content_type), ("Content-Length", str(len(body))),
                       ("Cache-Control", "no-store"), ("X-Content-Type-Options", "nosniff")])
    return Response(status, "OK" if status == 200 else "Error", headers, body)


def start_console(bus: Any, host: str = "127.0.0.1", port: int = 0, options: ConsoleOptions | None = None,
                  subscribe: bool = True) -> ConsoleServer:
    """Serve the console for `bus` (subscribing `<prefix>/**`) and return once it listens."""
    return ConsoleServer(bus, host, port, options, subscribe).start()
