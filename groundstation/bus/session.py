"""The Zenoh bus: one session per process, messages from `groundstation.bus.messages`.

Default: peer mode, listening on loopback only, multicast scouting off (an embedded
default that needs no router). Client mode connects to a router (`groundstation router`).
Commands are queryables: the handler gets the decoded request and returns a `Reply`;
malformed requests (larger than `messages.MAX_REQUEST_BYTES`, nested too deep, a number out
of range, a mistyped or out-of-range argument: `messages.decode`) get an error reply naming
the problem and never reach the handler; `serve_deferred` can hand them to a `refused`
callback instead (the station records them, in order with the other commands).
"""
from __future__ import annotations

import json
import logging
import queue
import threading
import time
from typing import Any, Callable

import zenoh

from groundstation.bus import messages
from groundstation.bus.config import BusSection, zenoh_reason
from groundstation.bus.keys import Keys
from groundstation.core.errors import UserError

log = logging.getLogger(__name__)


def zenoh_config(bus: BusSection, mode: str | None = None, listen: list[str] | None = None) -> zenoh.Config:
    """Build a zenoh.Config from the `[bus]` section (optionally overriding mode/listen)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode or bus.mode))
    eps = bus.listen if listen is None else listen
    conf.insert_json5("listen/endpoints", json.dumps(eps))
    conf.insert_json5("connect/endpoints", json.dumps(bus.connect))
    conf.insert_json5("scouting/multicast/enabled", "true" if bus.multicast_scouting else "false")
    if bus.timestamping:
        conf.insert_json5("timestamping/enabled", "true")
    # a tick's 150 messages come as one burst: zenoh's default keeps messages up to 1 ms for
    # batching while the link is busy, which was a third of the tick-to-subscriber latency tail
    conf.insert_json5("transport/link/tx/queue/batching/time_limit", "0")
    for key, value in bus.zenoh.items():
        try:
            conf.insert_json5(key, value)
        except Exception as exc:  # zenoh raises its own error type for bad json5
            raise UserError(f"bus.zenoh.{key}: zenoh refused {value!r}: {zenoh_reason(exc)}") from None
    return conf


def _origin(query: Any) -> str:
    """The querier's attachment (our clients send their session id), printable, at most 64 characters."""
    if query.attachment is None:
        return ""
    text = query.attachment.to_bytes()[:64].decode("utf-8", "replace")
    return "".join(c for c in text if c.isprintable())


class Bus:
    """A zenoh session plus the key space; thread-safe for publishing."""

    def __init__(self, bus: BusSection, listen: list[str] | None = None, mode: str | None = None) -> None:
        self.keys = Keys(bus.prefix)
        try:
            self.session = zenoh.open(zenoh_config(bus, mode=mode, listen=listen))
        except Exception as exc:
            reason = zenoh_reason(exc)
            eps = ", ".join(listen if listen is not None else bus.listen)
            hint = (f"is the router ({', '.join(bus.connect)}) running and reachable?" if "connect" in reason.lower()
                    else f"is the listen port free ({eps or 'none'}) and an address of this machine?")
            raise UserError(f"bus: cannot open zenoh session ({reason}); {hint}") from None
        self._publishers: dict[str, Any] = {}
        self._declared: list[Any] = []
        self._lock = threading.Lock()
        self._closed = False
        self.origin = str(self.session.zid())  # who we are, in our queries' attachment
        self._replies: queue.SimpleQueue[tuple[Any, str, bytes] | None] = queue.SimpleQueue()
        self._replier: threading.Thread | None = None

    # ---- publishing -----------------------------------------------------------------------
    def put(self, key: str, msg: Any) -> None:
        self.put_bytes(key, messages.encode(msg))

    def put_bytes(self, key: str, payload: bytes) -> None:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._declare(key)
        pub.put(payload)

    def declare_publishers(self, keys: list[str]) -> list[Any]:
        """Declare publishers ahead of their first message (declaring one takes a fraction of a ms);
        returns them in the order of `keys` (each has `put(payload)`), for callers that batch."""
        return [self._declare(key) for key in keys]

    def _declare(self, key: str) -> Any:
        with self._lock:
            pub = self._publishers.get(key)
            if pub is None:
                pub = self.session.declare_publisher(key, encoding=zenoh.Encoding.APPLICATION_JSON)
                self._publishers[key] = pub
        return pub

    # ---- subscribing ----------------------------------------------------------------------
    def subscribe(self, keyexpr: str, callback: Callable[[str, bytes], None]) -> Any:
        """`callback(key, payload_bytes)` on every sample (runs on a zenoh thread: keep it short)."""

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                callback(str(sample.key_expr), sample.payload.to_bytes())
            except Exception:  # a subscriber bug must not kill zenoh's thread silently
                log.exception("subscriber for %s failed", keyexpr)

        sub = self.session.declare_subscriber(keyexpr, on_sample)
        self._declared.append(sub)
        return sub

    # ---- commands -------------------------------------------------------------------------
    def serve(self, key: str, request_type: type, handler: Callable[[Any, str], messages.Reply]) -> Any:
        """Declare a queryable: `handler(request, key) -> Reply`; bad payloads get an error reply."""

        def on_query(query: zenoh.Query) -> None:
            qkey = str(query.key_expr)
            try:
                payload = query.payload.to_bytes() if query.payload is not None else b"{}"
                request = messages.decode(request_type, payload, where=qkey, max_bytes=messages.MAX_REQUEST_BYTES)
                reply = handler(request, qkey)
            except UserError as exc:
                reply = messages.Reply(ok=False, message=str(exc))
            except Exception as exc:
                log.exception("command handler for %s failed", qkey)
                reply = messages.Reply(ok=False, message=f"internal error: {exc}")
            query.reply(qkey, messages.encode(reply))

        q = self.session.declare_queryable(key, on_query)
        self._declared.append(q)
        return q

    def serve_deferred(self, key: str, request_type: type,
                       handler: Callable[[Any, str, Callable[[messages.Reply], None], str], None],
                       refused: Callable[[messages.RefusedRequest, str, Callable[[messages.Reply], None], str], None]
                       | None = None) -> Any:
        """Declare a queryable whose replies come later: `handler(request, key, respond, origin)`
        returns at once and `respond(reply)` is called from any thread when the answer is known
        (the bus's replier thread sends it). `origin` is the querier's attachment (a session id
        our clients send), "" when absent. A payload that cannot be read (or whose request breaks
        its documented bounds) never reaches `handler`: it goes to `refused(RefusedRequest, key,
        respond, origin)`, which must answer it (e.g. after recording it), or without `refused`
        gets its error reply at once."""

        def on_query(query: zenoh.Query) -> None:
            qkey = str(query.key_expr)
            payload = b""
            try:
                origin = _origin(query)
                payload = query.payload.to_bytes() if query.payload is not None else b"{}"
                request = messages.decode(request_type, payload, where=qkey, max_bytes=messages.MAX_REQUEST_BYTES)
            except UserError as exc:
                reason = str(exc)
            except Exception as exc:  # not a bad request: a bug here must still answer, in one line
                log.error("command for %s could not be read: %s", qkey, exc)
                reason = f"{qkey}: request could not be read ({type(exc).__name__})"
            else:
                reason = ""
            if reason:
                if refused is None:
                    query.reply(qkey, messages.encode(messages.Reply(ok=False, message=reason)))
                    return
                refused(messages.RefusedRequest.of(payload, reason), qkey,
                        lambda reply: self._replies.put((query, qkey, messages.encode(reply))), origin)
                return

            def respond(reply: messages.Reply) -> None:
                self._replies.put((query, qkey, messages.encode(reply)))

            try:
                handler(request, qkey, respond, origin)
            except UserError as exc:
                respond(messages.Reply(ok=False, message=str(exc)))

        self._start_replier()
        q = self.session.declare_queryable(key, on_query)
        self._declared.append(q)
        return q

    def _start_replier(self) -> None:
        with self._lock:
            if self._replier is None:
                self._replier = threading.Thread(target=self._reply_loop, name="bus-replier", daemon=True)
                self._replier.start()

    def _reply_loop(self) -> None:
        while True:
            item = self._replies.get()
            if item is None:
                return
            query, key, payload = item
            try:
                query.reply(key, payload)
                query.drop()
            except Exception as exc:  # the querier gave up (timeout) or the session closed
                log.debug("reply to %s not sent: %s", key, exc)

    def request(self, key: str, msg: Any, timeout: float = 2.0) -> messages.Reply:
        """Send a command and wait for the reply; raises UserError if nobody answers. The query
        carries this session's id as its attachment: the station gives each origin its turn."""
        if not 0 < timeout <= 3600:
            raise UserError(f"{key}: timeout must be within (0, 3600] s, got {timeout!r}")
        try:
            payload = messages.encode(msg)
        except (ValueError, TypeError) as exc:  # e.g. an infinite number: JSON has none
            raise UserError(f"{key}: cannot send this request: {exc}") from None
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            replies = self.session.get(key, payload=payload, timeout=max(left, 0.01), attachment=self.origin)
            for reply in replies:
                if reply.ok is not None:
                    return messages.decode(messages.Reply, reply.ok.payload.to_bytes(), where=key)
                assert reply.err is not None  # a zenoh reply is either ok or err
                raise UserError(f"{key}: error reply: {reply.err.payload.to_string()}")
            # no reply at once: no queryable matched (yet: a session that just opened may not have
            # the station's routes); the query never reached anyone, so asking again is safe. One
            # that matched but did not answer used up the whole timeout and is not sent again.
            if deadline - time.monotonic() < 0.5 * left or deadline - time.monotonic() < 0.06:
                break
            time.sleep(0.05)
        raise UserError(f"{key}: no reply within {timeout:g} s (is a station running on this bus?)")

    def alive_token(self) -> Any:
        tok = self.session.liveliness().declare_token(self.keys.alive)
        self._declared.append(tok)
        return tok

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._replier is not None:
            self._replies.put(None)
            self._replier.join(timeout=1.0)
        for d in reversed(self._declared):
            try:
                d.undeclare()
            except Exception:
                pass
        for p in self._publishers.values():
            try:
                p.undeclare()
            except Exception:
                pass
        self.session.close()

    def __enter__(self) -> "Bus":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
