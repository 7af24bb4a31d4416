"""The web front door: every HTTP request and websocket handshake must name the app itself.

Why: a page of any other origin that the therapist opens (a link, an advert) could otherwise
open `ws://127.0.0.1:PORT/` and send the same GUI messages a click sends (cross-site
WebSocket hijacking); a DNS-rebinding page (a foreign name resolving to 127.0.0.1) gets the
same through the Host header. So, before viser sees a request:

- Host must be one of the app's own names with the port the request arrived on
  (127.0.0.1, localhost, [::1], the bound host, the address the connection reached), or the
  host of an origin named with `--allow-origin` (a reverse proxy);
- Origin, when present, must be `http://` + one of those hosts or an `--allow-origin` origin;
  a websocket handshake must carry one (browsers always send it).

Anything else gets 403 before the handshake completes, so no app message is ever sent; the
refusal goes to the log and, through `WebGuard.sink`, to the session store's security log
(at most MAX_REPORTS_PER_MINUTE of a kind a minute: the rest are counted, and the count is
stored with the next one of that kind, or on its own once the minute is over).

Then every frame a connection sends is screened before viser decodes it (`screen_frame`):
binary msgpack only, at most MAX_FRAME_BYTES, one of the message types a viser browser sends
and this app uses, decoding as that type, and a GUI update may only set a control's `value`
(viser would set any property the client names: `disabled`, `visible`, even its callbacks).
A frame that fails is dropped and reported as `forged_message`; a connection that sends
MAX_BAD_FRAMES of them is closed. A value of the wrong type for its control (text for a
slider) passes the screen, which does not know the controls; viser's handler raises on it
before applying anything, and `quiet_value_errors` turns each of those tracebacks into a
count and at most one log line a minute (else a hostile page could flood the log).

viser has no hook for this, and binds its own websockets server inside a thread. The one
place that reaches in is `guarded_viser_server`: while it constructs the `ViserServer`, the
`websockets.asyncio.server.serve` call viser makes gets our `process_request` in front of
viser's own. It checks that this happened and fails loudly if a viser upgrade changes it.
"""

from __future__ import annotations

import asyncio
import contextvars
import http
import ipaddress
import logging
import math
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import urlsplit

import msgspec
import websockets.asyncio.server as ws_server
from viser import _messages as viser_messages
from websockets.typing import Data

from app.config import normalize_origin

log = logging.getLogger(__name__)

LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")
WILDCARD_HOSTS = ("0.0.0.0", "::", "")
MAX_REPORTS_PER_MINUTE = 30     # stored refusals; beyond that, counted and summarised
MAX_FRAME_BYTES = 1024 * 1024   # viser allows 50 MB; nothing this app takes is near 1 MB
MAX_BAD_FRAMES = 1000           # dropped frames before a connection is closed
# What a viser browser sends that this app uses (viser's client sends a few more: renders,
# uploads, share links, transform controls, commands, local storage, none of them used here).
CLIENT_MESSAGES = frozenset({
    "ViewerCameraMessage", "GuiUpdateMessage", "GuiButtonHoldMessage",
    "GuiFormSubmitMessage", "GuiFormDirtyMessage", "FileTransferPartAck",
    "ScenePointerMessage", "SceneNodeClickMessage"})
UNKNOWN_PEER = "unknown"        # a client whose address was not seen: all share one limit

# The peer address of the websocket connection whose task is running: set by the handler
# wrapper in `guarded_serve`; the tasks viser creates for that connection inherit it.
_PEER: contextvars.ContextVar[str] = contextvars.ContextVar("exoglove_peer", default="")


@dataclass(frozen=True)
class Refusal:
    """One refused request: `kind` is a security event kind, `source` the peer address."""

    kind: str          # "origin_refused" | "host_refused"
    source: str
    detail: str


def _bracket(host: str) -> str:
    """An IPv6 literal as it appears in Host and Origin: [::1]."""
    try:
        if ipaddress.ip_address(host).version == 6:
            return f"[{host}]"
    except ValueError:
        pass
    return host.lower()


@dataclass(frozen=True)
class GuardPolicy:
    """Which Host and Origin values a request may carry (see module doc)."""

    bound_host: str
    allowed_origins: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "allowed_origins",
                           tuple(normalize_origin(o) for o in self.allowed_origins))

    def own_hosts(self, local_ip: str, local_port: int) -> frozenset[str]:
        """The app's own `name:port` values for a connection that reached local_ip:port."""
        names = set(LOOPBACK_NAMES) | {_bracket(local_ip)}
        if self.bound_host not in WILDCARD_HOSTS:
            names.add(_bracket(self.bound_host))
        return frozenset(f"{n}:{local_port}" for n in names)

    def check(self, headers: Mapping[str, Sequence[str]], is_websocket: bool, local_ip: str,
              local_port: int) -> tuple[str, str] | None:
        """None if the request may pass, else (security event kind, why). `headers` maps
        "Host" and "Origin" to every value the request carried (one is expected)."""
        own = self.own_hosts(local_ip, local_port)
        proxied = {urlsplit(o).netloc for o in self.allowed_origins}
        host = list(headers.get("Host", ()))
        if len(host) != 1:
            return "host_refused", f"{len(host)} Host headers (one expected)"
        if host[0].strip().lower() not in own | proxied:
            return "host_refused", f"Host {host[0][:80]!r} is not this app"
        origin = list(headers.get("Origin", ()))
        if not origin:
            if is_websocket:
                return "origin_refused", "websocket handshake without an Origin"
            return None
        allowed = {f"http://{h}" for h in own} | set(self.allowed_origins)
        if len(origin) != 1 or origin[0].strip().lower() not in allowed:
            return "origin_refused", f"Origin {', '.join(origin)[:80]!r} is not this app"
        return None


@dataclass
class WebGuard:
    """The policy plus where refusals go: `sink` (set by the app) gets at most
    MAX_REPORTS_PER_MINUTE of each kind a minute (a flood of one kind hides no other); the
    rest are counted into the next one of that kind, or, if none comes by the time the
    window has room again, stored then as one summary (a flood that stops is still told)."""

    policy: GuardPolicy
    sink: Callable[[Refusal], None] | None = None
    refused: int = 0
    screened_frames: int = 0    # frames browsers sent after the handshake (all connections)
    dropped_frames: int = 0     # of those, the frames `screen_frame` kept from viser
    viser_refused: int = 0      # values viser's handler raised on (see module doc)
    _quiet_loops: set[int] = field(default_factory=set, repr=False)
    _last_refused_log_s: float = -math.inf

    def quiet_value_errors(self, loop: asyncio.AbstractEventLoop) -> None:
        """On viser's loop: count, rather than print, the ValueError and TypeError its
        message handler raises on a mistyped value; any other task error is printed."""
        if id(loop) in self._quiet_loops:
            return
        self._quiet_loops.add(id(loop))
        previous = loop.get_exception_handler()

        def handler(loop: asyncio.AbstractEventLoop, context: dict[str, Any]) -> None:
            exc = context.get("exception")
            task = context.get("future")
            coro = getattr(task, "get_coro", lambda: None)()
            if isinstance(exc, ValueError | TypeError) \
                    and getattr(coro, "__qualname__", "").endswith("_handle_incoming_message"):
                self.viser_refused += 1
                now = time.monotonic()
                if now - self._last_refused_log_s > 60.0:
                    self._last_refused_log_s = now
                    log.warning("viser refused a browser's value (%s: %s); %d so far",
                                type(exc).__name__, str(exc)[:80], self.viser_refused)
                return
            if previous is not None:
                previous(loop, context)
            else:
                loop.default_exception_handler(context)

        loop.set_exception_handler(handler)
    _windows: dict[str, list[float]] = field(default_factory=dict, repr=False)
    _unreported: dict[str, int] = field(default_factory=dict, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)
    _peers: dict[int, str] = field(default_factory=dict, repr=False)
    _last_unreported: dict[str, Refusal] = field(default_factory=dict, repr=False)
    _flush_timers: dict[str, threading.Timer] = field(default_factory=dict, repr=False)
    report_window_s: float = 60.0   # the minute of MAX_REPORTS_PER_MINUTE

    def attach(self, server: Any) -> None:
        """Learn each viser client's peer address as it connects (`peer_of`). The callbacks
        are coroutines, so viser awaits them on its loop in the connection's context, before
        it hands the client to the app's (thread-pool) callbacks."""
        async def joined(client: Any) -> None:
            self._peers[client.client_id] = _PEER.get() or UNKNOWN_PEER

        async def left(client: Any) -> None:
            self._peers.pop(client.client_id, None)

        server.on_client_connect(joined)
        server.on_client_disconnect(left)

    def peer_of(self, client_id: int) -> str:
        """The IP address viser client `client_id` connected from (UNKNOWN_PEER if none)."""
        return self._peers.get(client_id, UNKNOWN_PEER)

    def process_request(self, connection: ws_server.ServerConnection,
                        request: Any) -> Any:
        """websockets' `process_request`: a 403 response, or None to let the request on."""
        local = connection.local_address
        remote = connection.remote_address
        is_ws = any(u.lower() == "websocket" for u in request.headers.get_all("Upgrade"))
        headers = {n: request.headers.get_all(n) for n in ("Host", "Origin")}
        verdict = self.policy.check(headers, is_ws, str(local[0]), int(local[1]))
        if verdict is None:
            return None
        kind, why = verdict
        what = "websocket" if is_ws else "GET"
        self._report(Refusal(kind, f"{remote[0]}:{remote[1]}",
                             f"{what} {request.path[:60]}: {why}"))
        return connection.respond(http.HTTPStatus.FORBIDDEN,
                                  "Forbidden: this page may be opened only from the app's "
                                  "own address.\n")

    def _report(self, refusal: Refusal) -> None:
        now = time.monotonic()
        with self._lock:
            self.refused += 1
            kind = refusal.kind
            window = self._windows[kind] = [t for t in self._windows.get(kind, [])
                                            if now - t < self.report_window_s]
            if len(window) >= MAX_REPORTS_PER_MINUTE:
                self._unreported[kind] = self._unreported.get(kind, 0) + 1
                self._last_unreported[kind] = refusal
                if kind not in self._flush_timers:
                    # NOTE: without this, a flood that stopped left its count in memory for
                    # good: the security log showed 30 refusals of a thousand.
                    timer = threading.Timer(window[0] + self.report_window_s - now,
                                            self._flush_unreported, (kind,))
                    timer.daemon = True
                    self._flush_timers[kind] = timer
                    timer.start()
                return
            window.append(now)
            extra = self._unreported.pop(kind, 0)
            self._last_unreported.pop(kind, None)
        if extra:
            refusal = Refusal(refusal.kind, refusal.source,
                              f"{refusal.detail} (+{extra} more refused, not stored)")
        self._send(refusal)

    def _flush_unreported(self, kind: str) -> None:
        """The window has room again: store what is still counted of `kind` as one refusal
        (the last one counted, with the count of the others), unless a new refusal took it."""
        with self._lock:
            self._flush_timers.pop(kind, None)
            extra = self._unreported.pop(kind, 0)
            last = self._last_unreported.pop(kind, None)
            if not extra or last is None:
                return
            self._windows.setdefault(kind, []).append(time.monotonic())
        more = f" (+{extra - 1} more refused, not stored)" if extra > 1 else ""
        self._send(Refusal(last.kind, last.source, f"{last.detail}{more}"))

    def _send(self, refusal: Refusal) -> None:
        sink = self.sink
        if sink is not None:
            sink(refusal)        # the app logs and stores it
        else:
            log.warning("refused %s from %s: %s", refusal.kind, refusal.source, refusal.detail)


def screen_frame(data: Data) -> str | None:
    """None if a browser's frame may reach viser, else why not (see module doc)."""
    if not isinstance(data, bytes):
        return "a text frame"
    if len(data) > MAX_FRAME_BYTES:
        return f"a frame of {len(data)} bytes"
    try:
        mapping = msgspec.msgpack.decode(data)
    except (msgspec.DecodeError, ValueError, TypeError, RecursionError):
        return "not msgpack"
    if not isinstance(mapping, dict) or not isinstance(mapping.get("type"), str):
        return "no message type"
    name = mapping["type"]
    if name not in CLIENT_MESSAGES:
        return f"message type {name[:40]!r}, which a browser of this app does not send"
    if name == "GuiUpdateMessage":
        updates = mapping.get("updates")
        if not isinstance(updates, dict) or list(updates) != ["value"]:
            keys = list(updates)[:4] if isinstance(updates, dict) else type(updates).__name__
            return f"a GUI update of {keys!r}, not of a value"
        if not _plain_value(updates["value"]):
            return "a GUI value no control of a page holds"
    try:
        # Every field of its declared type (viser itself checks none), then viser's decode.
        msgspec.convert({k: v for k, v in mapping.items() if k != "type"},
                        _MESSAGE_TYPES[name])
        viser_messages.Message.deserialize(data)
    except Exception:  # noqa: BLE001 - any failure to decode is a malformed frame
        return f"a malformed {name}"
    return None


_MESSAGE_TYPES = {n: c for n, c in viser_messages.Message._subclass_from_type_string().items()
                  if n in CLIENT_MESSAGES}
if CLIENT_MESSAGES - set(_MESSAGE_TYPES):   # a viser upgrade renamed one: fail at import
    raise RuntimeError(f"viser has no message types {sorted(CLIENT_MESSAGES - set(_MESSAGE_TYPES))}"
                       ": update CLIENT_MESSAGES in app/web_guard.py")
MAX_TEXT_CHARS = 10_000


def _plain_value(value: object, nested: bool = False) -> bool:
    """A value a page's control can send: a flag, a finite number, a text, a short list."""
    if value is None or isinstance(value, bool):
        return True
    if isinstance(value, int):
        return abs(value) < 2**53
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, str):
        return len(value) <= MAX_TEXT_CHARS
    if isinstance(value, list | tuple) and not nested:
        return len(value) <= 64 and all(_plain_value(v, nested=True) for v in value)
    return False


class ScreenedConnection(ws_server.ServerConnection):
    """A websocket connection whose `recv` returns only frames `screen_frame` lets pass."""

    guard: WebGuard   # set on the subclass `guarded_serve` makes for its guard
    bad_frames = 0

    async def recv(self, decode: bool | None = None) -> Data:  # type: ignore[override]
        while True:
            self.guard.quiet_value_errors(asyncio.get_running_loop())
            data = await super().recv(decode)
            self.guard.screened_frames += 1
            why = screen_frame(data)
            if why is None:
                return data
            self.bad_frames += 1
            self.guard.dropped_frames += 1
            peer = self.remote_address
            self.guard._report(Refusal("forged_message", f"{peer[0]}:{peer[1]}",
                                       f"dropped {why}"))
            if self.bad_frames >= MAX_BAD_FRAMES:
                await self.close(1008, "too many malformed messages")


_serve_lock = threading.Lock()


@contextmanager
def guarded_serve(guard: WebGuard,
                  pages: Callable[[Any, Any], Any] | None = None) -> Iterator[list[int]]:
    """While inside, every `websockets.asyncio.server.serve` call gets `guard` in front of
    its own `process_request`, then `pages` (the app's own answers: app/stop_bar.py), which
    sees only requests the guard let pass. Yields a list that holds one entry per guarded
    call."""
    real_serve = ws_server.serve
    calls: list[int] = []

    def serve(handler: Any, *args: Any, process_request: Any = None, **kwargs: Any) -> Any:
        async def with_peer(connection: ws_server.ServerConnection) -> None:
            _PEER.set(str(connection.remote_address[0]))
            await handler(connection)

        def both(connection: ws_server.ServerConnection, request: Any) -> Any:
            refused = guard.process_request(connection, request)
            if refused is not None:
                return refused
            ours = pages(connection, request) if pages is not None else None
            if ours is not None or process_request is None:
                return ours
            return process_request(connection, request)

        calls.append(1)
        kwargs["max_size"] = MAX_FRAME_BYTES
        kwargs["create_connection"] = type("ScreenedConnection", (ScreenedConnection,),
                                           {"guard": guard})
        return real_serve(with_peer, *args, process_request=both, **kwargs)

    with _serve_lock:
        ws_server.serve = serve  # type: ignore[misc,assignment]
        try:
            yield calls
        finally:
            ws_server.serve = real_serve  # type: ignore[misc]
