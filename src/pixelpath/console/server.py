"""The console's web server: an ASGI app (Starlette on uvicorn) in a thread beside the loop.

* ``GET /`` the page, ``GET /static/...`` its script and style (shipped in the package, offline),
  ``GET /api/scene`` the scene; ``WS /ws`` the live connection (``docs/console.md``).
* Per connection, a sender sends the hub's newest packet only: the state message at camera rate,
  and the JPEG frame (binary, :data:`~pixelpath.console.messages.FRAME_HEADER` first) while fewer
  than :data:`IN_FLIGHT` frames are unacknowledged (the page acknowledges each frame it drew) — a
  slow browser gets fewer frames, a stalled one none, and neither ever reaches the loop.
* Security (Jupyter's defaults): bound to 127.0.0.1 unless told otherwise; any other address needs a
  token, checked on every HTTP request and WebSocket (``?token=``, an ``Authorization: token ...``
  header, or the cookie the page gets when opened with the token); on loopback without a token the
  ``Host`` must be a loopback name (DNS rebinding); a WebSocket whose ``Origin`` is not the page's own
  is refused; messages are limited in size and rate.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import ipaddress
import json
import secrets
import socket
import threading
import time
from collections import deque
from collections.abc import Sequence
from http.cookies import SimpleCookie
from importlib import resources
from typing import Any
from urllib.parse import parse_qs, urlsplit

from pixelpath.console.hub import ConsoleHub
from pixelpath.console.messages import MessageError, frame_header, parse_command
from pixelpath.errors import ConfigError

__all__ = ["ConsoleServer", "Security", "create_app", "is_loopback"]

COOKIE = "pixelpath_console_token"
INSTALL_HINT = 'the console needs FastAPI and uvicorn: pip install "pixelpath[console]"'


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or ``localhost``) is the loopback interface only.

    >>> is_loopback("127.0.0.1"), is_loopback("localhost"), is_loopback("0.0.0.0")
    (True, True, False)
    """
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


class Security:
    """The console's access rules.

    Parameters
    ----------
    bind_host : str
        The address the server binds (decides whether a token is required).
    port : int
    token : str, optional
        Required on every request when given; generated when the bind is not loopback and none is
        given (:attr:`token`).
    allow_origins : sequence of str
        Further ``Origin`` values a WebSocket may come from (default: the page's own only).
    max_message_chars : int
        Largest message from a browser.
    rate_per_s, burst : float
        Token bucket of messages per connection.
    """

    def __init__(
        self,
        bind_host: str,
        port: int,
        *,
        token: str | None = None,
        allow_origins: Sequence[str] = (),
        max_message_chars: int = 65_536,
        rate_per_s: float = 120.0,
        burst: float = 240.0,
    ) -> None:
        self.bind_host = bind_host
        self.port = port
        self.loopback = is_loopback(bind_host)
        if token is not None and not token:
            raise ConfigError("--token: must not be empty")
        self.token = token if token is not None else (None if self.loopback else _new_token())
        self.allow_origins = frozenset(o.rstrip("/") for o in allow_origins)
        self.max_message_chars = max_message_chars
        self.rate_per_s = rate_per_s
        self.burst = burst

    def check(self, scope: dict[str, Any]) -> str | None:
        """Why the HTTP request or WebSocket of ``scope`` is refused; None when it is allowed."""
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        host = headers.get("host", "")
        if self.token is None and not _loopback_host(host):
            return f"Host {host[:80]!r} is not this machine's loopback name"
        if self.token is not None and not self._has_token(scope, headers):
            return "missing or wrong token (open the URL printed at start)"
        if scope["type"] == "websocket":
            origin = headers.get("origin")
            if origin is not None and not self._origin_ok(origin, host):
                return f"Origin {origin[:80]!r} is not this console's"
        return None

    def _has_token(self, scope: dict[str, Any], headers: dict[str, str]) -> bool:
        assert self.token is not None
        given: list[str] = parse_qs(scope.get("query_string", b"").decode("latin-1")).get(
            "token", []
        )
        auth = headers.get("authorization", "")
        if auth.lower().startswith("token "):
            given.append(auth[6:].strip())
        if "cookie" in headers:
            jar: SimpleCookie = SimpleCookie()
            with contextlib.suppress(Exception):
                jar.load(headers["cookie"])
            if COOKIE in jar:
                given.append(jar[COOKIE].value)
        want = self.token.encode()
        return any(hmac.compare_digest(g.encode(), want) for g in given)

    def _origin_ok(self, origin: str, host: str) -> bool:
        origin = origin.rstrip("/")
        if origin in self.allow_origins:
            return True
        parts = urlsplit(origin)
        return parts.scheme in ("http", "https") and parts.netloc.lower() == host.lower()


def _new_token() -> str:
    return secrets.token_hex(24)


def _loopback_host(host: str) -> bool:
    name = host.rsplit(":", 1)[0] if not host.endswith("]") else host
    if host.startswith("["):
        name = host[: host.find("]") + 1]
    return is_loopback(name)


class _Connection:
    """One browser: its newest-packet signal, its events, its acknowledgement state."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop
        self.ready = asyncio.Event()
        self.events: deque[dict[str, Any]] = deque(maxlen=2000)
        self.events_lock = threading.Lock()
        self.awaiting: dict[int, float] = {}  # frame id -> when sent (monotonic), not yet drawn
        self.sent_at = 0.0  # when the oldest unacknowledged frame was sent
        self.frames_sent = 0
        self.frames_dropped = 0

    def notify(self) -> None:
        with contextlib.suppress(RuntimeError):  # the event loop has closed
            self.loop.call_soon_threadsafe(self.ready.set)

    def push_events(self, events: Sequence[dict[str, Any]]) -> None:
        with self.events_lock:
            self.events.extend(events)

    def wants_frame(self) -> bool:
        return len(self.awaiting) < IN_FLIGHT

    def acknowledge(self, frame_id: int) -> None:
        self.awaiting.pop(frame_id, None)
        self.sent_at = min(self.awaiting.values(), default=0.0)

    def stalled(self, now: float) -> bool:
        return bool(self.awaiting) and now - self.sent_at > STALL_S

    def take_events(self) -> list[dict[str, Any]]:
        with self.events_lock:
            out = list(self.events)
            self.events.clear()
        return out


#: After this long without an acknowledgement the browser is taken as stalled: nothing more is
#: sent to it until it acknowledges (or, for frames, this long has passed again).
STALL_S = 2.0

#: Frames a browser may have unacknowledged (sent, not yet drawn). One frame in flight bounds the
#: frame rate by the whole round trip (encode, send, decode, draw, acknowledge); two let the next
#: frame travel while the page decodes and draws the last (``docs/console.md``: measured both).
IN_FLIGHT = 2


def create_app(hub: ConsoleHub, security: Security) -> Any:
    """The console's ASGI app (Starlette, which FastAPI is built on) for ``hub`` with ``security``."""
    try:
        from starlette.applications import Starlette
        from starlette.requests import Request
        from starlette.responses import HTMLResponse, JSONResponse
        from starlette.routing import Mount, Route, WebSocketRoute
        from starlette.staticfiles import StaticFiles
        from starlette.websockets import WebSocket, WebSocketDisconnect
    except ImportError as exc:
        raise ConfigError(INSTALL_HINT) from exc

    static = resources.files("pixelpath.console").joinpath("static")

    async def index(request: Request) -> HTMLResponse:
        text = static.joinpath("index.html").read_text("utf-8")
        return HTMLResponse(text, headers={"Cache-Control": "no-store"})

    async def scene(request: Request) -> JSONResponse:
        return JSONResponse(hub.scene.message())

    async def ws(websocket: WebSocket) -> None:
        await websocket.accept()
        conn = _Connection(asyncio.get_running_loop())
        lock = asyncio.Lock()

        async def send_text(text: str) -> None:
            async with lock:
                await websocket.send_text(text)

        hub.attach(conn)
        sender = asyncio.create_task(_sender(websocket, conn, hub, lock))
        bucket = _Bucket(security.rate_per_s, security.burst)
        try:
            await send_text(json.dumps(hub.scene.message()))
            await send_text(json.dumps(hub.paths_message()))
            history = hub.history_message()
            if history is not None:
                await send_text(json.dumps(history, allow_nan=False))
            conn.ready.set()
            while True:
                msg = await websocket.receive()
                if msg["type"] == "websocket.disconnect":
                    break
                data = msg.get("text")
                if data is None:
                    data = msg.get("bytes") or b""
                reply = _handle(hub, conn, bucket, security, data)
                if reply is not None:
                    await send_text(json.dumps(reply, allow_nan=False))
        except WebSocketDisconnect:
            pass
        finally:
            hub.detach(conn)
            sender.cancel()
            with contextlib.suppress(BaseException):
                await sender

    app = Starlette(
        routes=[
            Route("/", index),
            Route("/api/scene", scene),
            Mount("/static", StaticFiles(directory=str(static)), name="static"),
            WebSocketRoute("/ws", ws),
        ]
    )
    return _Guard(app, security)


def _handle(
    hub: ConsoleHub, conn: _Connection, bucket: _Bucket, security: Security, data: str | bytes
) -> dict[str, Any] | None:
    """One message from the browser: its reply (an ``error`` for anything refused)."""
    try:
        if not bucket.take():
            raise MessageError(
                "rate_limited", f"message: more than {security.rate_per_s:g} messages per second"
            )
        if isinstance(data, bytes):
            raise MessageError("bad_message", "message: binary messages are not accepted")
        cmd = parse_command(data, max_chars=security.max_message_chars)
        if cmd.type == "ack":
            conn.acknowledge(cmd.frame_id)
            return None
        return hub.command(cmd)
    except MessageError as exc:
        return exc.reply()


async def _sender(websocket: Any, conn: _Connection, hub: ConsoleHub, lock: asyncio.Lock) -> None:
    """Send the newest packet whenever there is one; frames only when the last one was drawn."""
    last_seq = -1
    paths_version = hub.paths_message()["version"]
    history_version = hub.latest.history_version if hub.latest is not None else 0
    while True:
        await conn.ready.wait()
        conn.ready.clear()
        packet = hub.latest
        if conn.stalled(time.monotonic()):
            # stalled: nothing more until it acknowledges (events wait in its queue)
            if packet is not None and packet.seq != last_seq and packet.jpeg is not None:
                conn.frames_dropped += 1
            last_seq = packet.seq if packet is not None else last_seq
            continue
        async with lock:
            if packet is not None and packet.paths_version != paths_version:
                paths = hub.paths_message()
                paths_version = paths["version"]
                await websocket.send_text(json.dumps(paths))
            if packet is not None and packet.history_version != history_version:
                history_version = packet.history_version
                history = hub.history_message()
                if history is not None:
                    await websocket.send_text(json.dumps(history, allow_nan=False))
            events = conn.take_events()
            if events:
                await websocket.send_text(json.dumps({"type": "events", "events": events}))
            if packet is None or packet.seq == last_seq:
                continue
            last_seq = packet.seq
            await websocket.send_text(packet.state_text)
            if packet.jpeg is None:
                continue
            if not conn.wants_frame():
                conn.frames_dropped += 1
                continue
            now = time.monotonic()
            if not conn.awaiting:
                conn.sent_at = now
            conn.awaiting[packet.seq & 0xFFFFFFFF] = now
            head = frame_header(
                packet.seq,
                packet.t_s,
                packet.capture_wall_ms,
                packet.taken_wall_ms,
                packet.encoded_wall_ms,
                time.time() * 1000.0,
            )
            await websocket.send_bytes(head + packet.jpeg)
            conn.frames_sent += 1


class _Bucket:
    """A token bucket: ``rate`` messages per second, ``burst`` at once."""

    def __init__(self, rate: float, burst: float) -> None:
        self.rate, self.burst = rate, burst
        self.level = burst
        self.t = time.monotonic()

    def take(self) -> bool:
        now = time.monotonic()
        self.level = min(self.burst, self.level + (now - self.t) * self.rate)
        self.t = now
        if self.level < 1.0:
            return False
        self.level -= 1.0
        return True


class _Guard:
    """ASGI middleware: every HTTP request and WebSocket passes :meth:`Security.check` first.

    A page opened with ``?token=`` gets the token as a cookie (HttpOnly, SameSite=Strict), so that
    its script, style and WebSocket carry it.
    """

    def __init__(self, app: Any, security: Security) -> None:
        self.app = app
        self.security = security

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        why = self.security.check(scope)
        if why is not None:
            if kind == "websocket":
                await receive()  # websocket.connect
                await send({"type": "websocket.close", "code": 1008, "reason": why[:120]})
                return
            body = json.dumps({"error": "forbidden", "message": why}).encode()
            await send(
                {
                    "type": "http.response.start",
                    "status": 403,
                    "headers": [
                        (b"content-type", b"application/json"),
                        (b"content-length", str(len(body)).encode()),
                    ],
                }
            )
            await send({"type": "http.response.body", "body": body})
            return
        token = self.security.token
        if kind == "http" and token is not None and b"token=" in scope.get("query_string", b""):
            cookie = f"{COOKIE}={token}; HttpOnly; SameSite=Strict; Path=/".encode()

            async def send_cookie(message: dict[str, Any]) -> None:
                if message["type"] == "http.response.start":
                    message = dict(message)
                    message["headers"] = [*message.get("headers", []), (b"set-cookie", cookie)]
                await send(message)

            await self.app(scope, receive, send_cookie)
            return
        await self.app(scope, receive, send)


class ConsoleServer:
    """uvicorn serving :func:`create_app` in a thread (its own event loop), beside the loop.

    The socket is bound at construction (so a port in use fails at once, in the caller's thread);
    :meth:`start` serves, :meth:`close` stops.

    Parameters
    ----------
    hub : ConsoleHub
    host : str
        Default 127.0.0.1. Any other address requires a token (generated unless given).
    port : int
        0: any free port (see :attr:`port`).
    token : str, optional
    allow_origins : sequence of str
    """

    def __init__(
        self,
        hub: ConsoleHub,
        *,
        host: str = "127.0.0.1",
        port: int = 8780,
        token: str | None = None,
        allow_origins: Sequence[str] = (),
    ) -> None:
        try:
            import uvicorn
        except ImportError as exc:
            raise ConfigError(INSTALL_HINT) from exc
        if not 0 <= port <= 65535:
            raise ConfigError(f"--port: must be in 0..65535, got {port}")
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        # IPPROTO_TCP named: asyncio turns Nagle's algorithm off (TCP_NODELAY) only on sockets
        # whose proto says TCP, and a connection inherits the listening socket's. With Nagle on,
        # a frame waited for the browser's (delayed, up to 40 ms) acknowledgement of the state
        # message sent just before it: 44 ms median from socket to page (docs/console.md)
        sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        try:
            sock.bind((host, port))
        except OSError as exc:
            sock.close()
            raise ConfigError(
                f"--port: cannot listen on {host}:{port}: {exc.strerror or exc}"
            ) from None
        sock.listen(64)
        self._sock = sock
        self.host = host
        self.port = int(sock.getsockname()[1])
        self.security = Security(host, self.port, token=token, allow_origins=allow_origins)
        self.hub = hub
        self.app = create_app(hub, self.security)
        config = uvicorn.Config(
            self.app,
            ws="websockets-sansio",
            ws_max_size=1 << 20,
            # frames are JPEG, which does not deflate: per-message compression only cost CPU on
            # both ends (transit median 13-20 ms without it, 19-34 ms with it, docs/console.md)
            ws_per_message_deflate=False,
            log_level="warning",
            access_log=False,
            lifespan="off",
            timeout_graceful_shutdown=1,
        )
        self._server = uvicorn.Server(config)
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        """The page's address (with the token, if one is required)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        if self.host in ("0.0.0.0", "::"):
            host = socket.gethostname()
        tail = f"/?token={self.security.token}" if self.security.token else "/"
        return f"http://{host}:{self.port}{tail}"

    def start(self) -> None:
        """Serve in a thread; returns when the server accepts connections."""
        if self._thread is not None:
            return
        self.hub.start()
        self._thread = threading.Thread(
            target=lambda: asyncio.run(self._server.serve(sockets=[self._sock])),
            name="console-server",
            daemon=True,
        )
        self._thread.start()
        deadline = time.monotonic() + 10.0
        while not self._server.started and time.monotonic() < deadline:
            if not self._thread.is_alive():
                raise ConfigError("console: the web server did not start")
            time.sleep(0.01)

    def close(self) -> None:
        """Stop serving (and the hub's thread)."""
        self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._sock.close()
        self.hub.close()

    def __enter__(self) -> ConsoleServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
