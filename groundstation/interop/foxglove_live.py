"""Foxglove live view: the bus served through foxglove-sdk's WebSocket server with Foxglove schemas.

Clients may offer either name of the protocol: `foxglove.sdk.v1` (the current Foxglove app) or
`foxglove.websocket.v1` (the `@foxglove/ws-protocol` reference client, Lichtblick, older Foxglove
Studio); `ProtocolFront` accepts both and relays to the SDK server.

`start_foxglove(bus, host="127.0.0.1", port=8765) -> FoxgloveLive` subscribes `<prefix>/**`
and logs `foxglove_schemas.translate(...)` of every message to channels of its own
`foxglove.Context` (so tests and several servers never share channels). Open the Foxglove
app, "Open connection", `ws://127.0.0.1:8765`, and load `config/foxglove-layout.json`.
The SDK queues per client (message backlog) and drops the oldest data for slow clients,
so the zenoh callback never blocks. `export_mcap(recording, out)` writes the same
Foxglove channels next to a recording's own, so a recording and the live view look alike.
"""
from __future__ import annotations

import asyncio
import json
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterable

import foxglove

from groundstation.core.errors import UserError
from groundstation.interop.foxglove_schemas import translate, view_schema


class FoxgloveSink:
    """Channels created on first use, one per topic, in one `foxglove.Context`."""

    def __init__(self, context: foxglove.Context) -> None:
        self.context = context
        self.channels: dict[str, foxglove.Channel] = {}
        self._lock = threading.Lock()
        self._offset: float | None = None
        self.count = 0

    def channel(self, topic: str, schema_name: str, schema: dict) -> foxglove.Channel:
        ch = self.channels.get(topic)
        if ch is None:
            with self._lock:
                ch = self.channels.get(topic)
                if ch is None:
                    ch = foxglove.Channel(topic, schema=foxglove.Schema(
                        name=schema_name, encoding="jsonschema", data=json.dumps(schema).encode()),
                        message_encoding="json", context=self.context)
                    self.channels[topic] = ch
        return ch

    def feed(self, key: str, payload: bytes) -> None:
        """Bus callback: translate and log now (station time mapped onto the wall clock)."""
        now_ns = time.time_ns()
        if self._offset is None:
            try:
                self._offset = now_ns / 1e9 - float(json.loads(payload).get("t", 0.0))
            except (ValueError, AttributeError, TypeError):
                return
        for topic, name, schema, data in translate(key, payload, self._offset):
            self.channel(topic, name, schema).log(data, log_time=now_ns)
            self.count += 1


SDK_PROTOCOL = "foxglove.sdk.v1"  # what foxglove-sdk's server speaks (the current Foxglove app offers it)
LEGACY_PROTOCOL = "foxglove.websocket.v1"  # the ws-protocol reference client, older Foxglove Studio, Lichtblick


class ProtocolFront:
    """The public WebSocket endpoint: accepts clients offering `foxglove.sdk.v1` or `foxglove.websocket.v1`
    and relays each connection, frame for frame, to the SDK server on a loopback port.

    foxglove-sdk 0.30 answers HTTP 400 to a client that offers only `foxglove.websocket.v1`, though
    `foxglove.sdk.v1` is the same protocol under a new name (same JSON control operations, same
    binary opcodes; the SDK adds operations older clients ignore). The relay costs one copy per
    frame in this process's asyncio thread, never the bus callback's time."""

    def __init__(self, host: str, port: int, upstream_port: int) -> None:
        self.host, self._requested, self.port = host, port, 0
        self.upstream = f"ws://127.0.0.1:{upstream_port}"
        self.connections = {SDK_PROTOCOL: 0, LEGACY_PROTOCOL: 0}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="foxglove-front", daemon=True)
        self._thread.start()
        if not self._ready.wait(10.0) or self._error is not None:
            raise UserError(f"foxglove: cannot listen on {host}:{port} ({self._error or 'timed out'})")

    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:
            self._error = exc
            self._ready.set()

    async def _main(self) -> None:
        from websockets.asyncio.server import serve

        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        async with serve(self._relay, self.host, self._requested, subprotocols=[SDK_PROTOCOL, LEGACY_PROTOCOL],  # type: ignore[list-item]
                         compression=None, max_size=None, ping_interval=None) as server:
            self.port = next(iter(server.sockets)).getsockname()[1]
            self._ready.set()
            await self._stop.wait()

    async def _relay(self, client: Any) -> None:
        from websockets.asyncio.client import connect
        from websockets.exceptions import ConnectionClosed

        self.connections[client.subprotocol] = self.connections.get(client.subprotocol, 0) + 1
        try:
            async with connect(self.upstream, subprotocols=[SDK_PROTOCOL], compression=None, max_size=None,  # type: ignore[list-item]
                               ping_interval=None, open_timeout=5) as server:
                async def pump(src: Any, dst: Any) -> None:
                    try:
                        async for frame in src:
                            await dst.send(frame)
                    except ConnectionClosed:
                        pass
                    finally:
                        await dst.close()

                await asyncio.gather(pump(client, server), pump(server, client))
        except (OSError, ConnectionClosed, asyncio.TimeoutError):
            await client.close(1011, "foxglove server unavailable")

    def close(self) -> None:
        if self._loop is not None and self._stop is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._stop.set)
            self._thread.join(timeout=5.0)


class FoxgloveLive:
    """A running Foxglove WebSocket server fed from the bus; `close()` stops both. Clients connect to
    `url` with either protocol name (`ProtocolFront`)."""

    def __init__(self, bus: Any, host: str = "127.0.0.1", port: int = 8765, name: str = "groundstation") -> None:
        self.context = foxglove.Context()
        self.sink = FoxgloveSink(self.context)
        try:
            self.server = foxglove.start_server(name=name, host="127.0.0.1", port=0, context=self.context)
        except Exception as exc:
            raise UserError(f"foxglove: cannot start the server ({exc})") from None
        try:
            self.front = ProtocolFront(host, port, self.server.port)
        except UserError:
            self.server.stop()
            raise
        self.host = host
        self._sub = bus.subscribe(f"{bus.keys.prefix}/**", self.sink.feed) if bus is not None else None

    @property
    def port(self) -> int:
        return self.front.port

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def close(self) -> None:
        if self._sub is not None:
            try:
                self._sub.undeclare()
            except Exception:
                pass
            self._sub = None
        self.front.close()
        self.server.stop()


def start_foxglove(bus: Any, host: str = "127.0.0.1", port: int = 8765) -> FoxgloveLive:
    return FoxgloveLive(bus, host, port)


def export_mcap(recording: str | Path, out: str | Path, read: Callable[[Path], Iterable[tuple[str, int, bytes]]]) -> int:
    """Copy a recording and add the Foxglove channels it lacks (same schemas as the live view); returns
    messages added. A topic the recording already carries (a station recording with `[recording] foxglove`
    has them all) is never added again. `read(path)` yields the recording's (topic, log time ns, payload),
    e.g. `recording.reader.read_messages`."""
    from mcap.writer import CompressionType, Writer

    from groundstation.bus import messages
    from groundstation.bus.keys import Keys

    src, dst = Path(recording), Path(out)
    if dst.exists() and src.resolve() == dst.resolve():
        raise UserError(f"{dst}: the output must be a new file, not the recording itself")
    carried = {topic for topic, _, _ in read(src)}
    keys = Keys(_prefix_of(carried))
    schemas: dict[str, int] = {}
    channels: dict[str, int] = {}
    added, offset = 0, None
    dst.parent.mkdir(parents=True, exist_ok=True)
    with open(dst, "wb") as f:
        w = Writer(f, chunk_size=1 << 20, compression=CompressionType.ZSTD, enable_data_crcs=True)
        w.start(profile="", library="groundstation foxglove export")

        def channel(topic: str, name: str, schema: dict | None) -> int:
            if topic not in channels:
                if schema is None:
                    name = ""
                if name not in schemas:
                    schemas[name] = 0 if schema is None else w.register_schema(
                        name=name, encoding="jsonschema", data=json.dumps(schema).encode())
                channels[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=schemas[name])
            return channels[topic]

        for topic, t_ns, payload in read(src):
            tp = keys.message_type(topic)
            if topic.startswith("/") or tp is None:  # a Foxglove view already in the recording, or unknown
                ch = channel(topic, *view_schema(topic, payload))
            else:
                ch = channel(topic, messages.type_name(tp), messages.json_schema(tp))
            w.add_message(channel_id=ch, log_time=t_ns, data=payload, publish_time=t_ns)
            if topic.startswith("/"):
                continue
            if offset is None:
                try:
                    offset = t_ns / 1e9 - float(json.loads(payload).get("t", 0.0))
                except (ValueError, AttributeError, TypeError):
                    continue
            for ftopic, name, schema, data in translate(topic, payload, offset):
                if ftopic in carried:
                    continue
                w.add_message(channel_id=channel(ftopic, name, schema), log_time=t_ns, data=data, publish_time=t_ns)
                added += 1
        w.finish()
    return added


def _prefix_of(topics: set[str]) -> str:
    for topic in sorted(topics):
        parts = topic.split("/")
        if "drone" in parts and not topic.startswith("/"):
            return "/".join(parts[: parts.index("drone")]) or "gs"
    return "gs"


def layout_json(drones: list[str]) -> str:
    """A Foxglove layout for these drones: 3D view of the arena from above, plots of cross-track error
    and battery (the Plot panel reads /drones/<name>/state, in recordings at the pose view's rate, live at
    every tick), alerts in a Log panel (foxglove.Log, filtered by level). Every topic it names is in both
    a station recording and the live view."""
    import foxglove.layouts as fl

    scene_topics = ["/scene/arena", "/scene/regions", "/scene/paths", "/scene/events", "/scene/coverage"]
    topics: dict = {t: fl.BaseRendererSceneUpdateTopicSettings(visible=True) for t in scene_topics}
    topics.update({f"/drones/{d}/pose": fl.BaseRendererPoseTopicSettings(visible=True, type="arrow") for d in drones})
    three_d = fl.ThreeDeePanel(title="arena", config=fl.ThreeDeeConfig(
        follow_tf="world", fixed_frame="world", follow_mode="follow-none", topics=topics,
        camera_state=fl.ThreeDeeCameraState(distance=7.0, perspective=True, phi=50.0, target_offset=(2.0, 2.0, 0.0),
                                            theta_offset=-90.0)))

    def plot(field_name: str, label: str) -> Any:
        return fl.PlotPanel(title=label, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=f"/drones/{d}/state.{field_name}") for d in drones],
            show_legend=True, y_axis_label=label, time_window_mode="sliding", following_view_width=60.0))

    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=three_d),
        fl.SplitItem(proportion=2, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(content=plot("cross_track_error", "cross-track error (m)")),
            fl.SplitItem(content=plot("battery_v", "battery (V)")),
            fl.SplitItem(content=fl.LogPanel(title="alerts", config=fl.LogConfig(
                topic_to_render="/alerts", min_log_level=2, show_name=True, show_level=True))),
        ])),
    ]))
    return json.dumps(json.loads(layout.to_json()), indent=2) + "\n"
