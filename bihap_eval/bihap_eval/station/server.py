"""The station's HTTP + WebSocket server (aiohttp), in its own thread and asyncio event loop.

rclpy-free: the node hands it a :class:`Handler` (what to answer, what to show) and
the page's files. Routes: ``GET /`` (the page), ``GET /station.js``, ``GET /station.css``
(served from memory, so no path from a request ever reaches the file system),
``GET /ws`` (the WebSocket), anything else 404.

Every display tick (``display_rate`` Hz, drift-free schedule) the handler's state
snapshot is sent to every page; a page whose socket buffer is over
:data:`SEND_BUFFER_LIMIT` bytes skips ticks instead of growing the buffer.

Browser-side protection, since a page from any web site could talk to a loopback
server: a request whose ``Host`` is not an allowed name (loopback names when bound
to loopback; DNS rebinding) or a WebSocket whose ``Origin`` is present and not this
server's own (cross-site WebSocket hijacking) is refused with 403 and counted
(``bad_host`` / ``bad_origin``); more than ``max_clients`` pages: 503
(``too_many_clients``). Frames over ``ws_max_size`` bytes close that socket
(aiohttp's limit); smaller ones are validated by the handler.
"""
from __future__ import annotations

import asyncio
import json
import secrets
import threading
from typing import Any, Protocol
from urllib.parse import urlsplit

from aiohttp import WSMsgType, web

#: A page whose unsent data exceeds this skips display ticks (bytes).
SEND_BUFFER_LIMIT = 256 * 1024
#: Host names always allowed (the loopback names).
LOOPBACK_NAMES = frozenset({"127.0.0.1", "localhost", "::1", "[::1]"})


class Handler(Protocol):
    """What the server asks the node (called from the server's thread)."""

    def on_connect(self, client: str) -> list[dict]: ...
    def on_message(self, client: str, data: str | bytes) -> list[dict]: ...
    def on_disconnect(self, client: str) -> None: ...
    def snapshot(self) -> dict: ...
    def control_view(self, client: str) -> dict: ...
    def count(self, what: str) -> None: ...


def _host_name(host_header: str) -> str:
    """The name part of a ``Host`` header (``[::1]:80`` -> ``[::1]``, ``a:80`` -> ``a``)."""
    h = host_header.strip().lower()
    if h.startswith("["):
        return h[: h.find("]") + 1] if "]" in h else h
    return h.rsplit(":", 1)[0] if h.count(":") == 1 else h


class StationServer:
    """aiohttp app on ``host:port`` in a daemon thread; :meth:`start` blocks until it listens.

    Args:
        handler: see :class:`Handler`.
        files: URL path -> (body, content type), e.g. ``{"/": (html, "text/html")}``.
        host, port: bind address (port 0: any free port; :attr:`port` has the real one).
        display_rate: state pushes per second.
        allow_any_host: accept any ``Host`` header (bound to a non-loopback address).
        max_clients: open WebSockets at most.
        ws_max_size: aiohttp's frame size limit (a larger frame closes the socket).
    """

    def __init__(self, handler: Handler, files: dict[str, tuple[bytes, str]], *, host: str, port: int,
                 display_rate: float, allow_any_host: bool = False, max_clients: int = 8,
                 ws_max_size: int = 64 * 1024) -> None:
        self.handler = handler
        self.files = dict(files)
        self.host, self.port = host, int(port)
        self.period = 1.0 / float(display_rate)
        self.allow_any_host = allow_any_host
        self.max_clients = int(max_clients)
        self.ws_max_size = int(ws_max_size)
        self.clients: dict[str, web.WebSocketResponse] = {}
        self.ticks = 0
        self.sent = 0
        self.skipped = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._runner: web.AppRunner | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._stopping = False

    # ------------------------------------------------------------ lifecycle
    def start(self, timeout: float = 10.0) -> tuple[str, int]:
        """Start the thread and bind; (host, port). OSError when the address cannot be bound."""
        self._thread = threading.Thread(target=self._run, name="station-http", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout):
            raise OSError(f"the station server did not start within {timeout:g} s")
        if self._error is not None:
            raise self._error
        return self.host, self.port

    def _run(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        asyncio.set_event_loop(loop)
        try:
            loop.run_until_complete(self._bind())
        except BaseException as exc:  # noqa: BLE001 - reported to start()
            self._error = exc if isinstance(exc, OSError) else OSError(str(exc))
            self._ready.set()
            loop.close()
            return
        self._ready.set()
        tick = loop.create_task(self._display_loop())
        try:
            loop.run_forever()
        finally:
            tick.cancel()
            loop.run_until_complete(asyncio.gather(tick, return_exceptions=True))
            loop.close()

    async def _bind(self) -> None:
        app = web.Application(middlewares=[self._guard])
        for path in self.files:
            app.router.add_get(path, self._file)
        app.router.add_get("/ws", self._websocket)
        self._runner = web.AppRunner(app, access_log=None, handle_signals=False)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port, reuse_address=True)
        await site.start()
        sock = site._server.sockets[0] if site._server and site._server.sockets else None  # noqa: SLF001
        if sock is not None:
            self.port = int(sock.getsockname()[1])

    def stop(self, timeout: float = 5.0) -> None:
        """Close every socket, stop the loop, join the thread (idempotent)."""
        loop = self._loop
        if loop is None or self._stopping or not loop.is_running():
            return
        self._stopping = True

        async def shutdown() -> None:
            for ws in list(self.clients.values()):
                await ws.close(code=1001, message=b"station stopping")
            if self._runner is not None:
                await self._runner.cleanup()

        try:
            asyncio.run_coroutine_threadsafe(shutdown(), loop).result(timeout)
        except Exception:  # noqa: BLE001 - best effort at shutdown
            pass
        loop.call_soon_threadsafe(loop.stop)
        if self._thread is not None:
            self._thread.join(timeout)

    # ------------------------------------------------------------ HTTP
    @web.middleware
    async def _guard(self, request: web.Request, handler: Any) -> web.StreamResponse:
        if not self.allow_any_host and _host_name(request.host) not in LOOPBACK_NAMES:
            self.handler.count("bad_host")
            return web.Response(status=403, text="forbidden host\n")
        return await handler(request)

    def _headers(self, request: web.Request) -> dict[str, str]:
        return {"Cache-Control": "no-store", "X-Content-Type-Options": "nosniff",
                "Referrer-Policy": "no-referrer",
                "Content-Security-Policy": (f"default-src 'self'; connect-src 'self' ws://{request.host}; "
                                            "img-src 'self' data:; frame-ancestors 'none'")}

    async def _file(self, request: web.Request) -> web.Response:
        body, ctype = self.files[request.path]
        return web.Response(body=body, content_type=ctype, charset="utf-8", headers=self._headers(request))

    def _origin_ok(self, request: web.Request) -> bool:
        origin = request.headers.get("Origin")
        if origin is None:
            return True   # not a browser (tests, scripts): the Host check above still applies
        try:
            o = urlsplit(origin)
        except ValueError:
            return False
        return o.scheme in ("http", "https") and o.netloc.lower() == request.host.lower()

    async def _websocket(self, request: web.Request) -> web.StreamResponse:
        if not self._origin_ok(request):
            self.handler.count("bad_origin")
            return web.Response(status=403, text="forbidden origin\n")
        if len(self.clients) >= self.max_clients:
            self.handler.count("too_many_clients")
            return web.Response(status=503, text="too many pages\n")
        ws = web.WebSocketResponse(max_msg_size=self.ws_max_size, heartbeat=20.0)
        await ws.prepare(request)
        client = secrets.token_hex(4)
        while client in self.clients:
            client = secrets.token_hex(4)
        self.clients[client] = ws
        try:
            for reply in self.handler.on_connect(client):
                await ws.send_str(json.dumps(reply))
            async for msg in ws:
                if msg.type in (WSMsgType.TEXT, WSMsgType.BINARY):
                    for reply in self.handler.on_message(client, msg.data):
                        await ws.send_str(json.dumps(reply))
                elif msg.type == WSMsgType.ERROR:
                    self.handler.count("socket_errors")
                    break
            if ws.close_code == 1009:   # aiohttp closed it: a frame over ws_max_size
                self.handler.count("oversized_frames")
        except (ConnectionError, asyncio.CancelledError, RuntimeError):
            pass
        finally:
            self.clients.pop(client, None)
            self.handler.on_disconnect(client)
        return ws

    # ------------------------------------------------------------ display loop
    async def _display_loop(self) -> None:
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        while True:
            next_t += self.period
            delay = next_t - loop.time()
            if delay < -self.period:      # fell behind (a busy machine): no catch-up burst
                next_t = loop.time()
                delay = 0.0
            await asyncio.sleep(max(delay, 0.0))
            if not self.clients:
                continue
            try:
                await self._broadcast()
            except Exception:  # noqa: BLE001 - one bad tick must not end the display
                self.handler.count("display_errors")

    async def _broadcast(self) -> None:
        self.ticks += 1
        state = self.handler.snapshot()
        for client, ws in list(self.clients.items()):
            if ws.closed:
                continue
            transport = ws._req.transport if ws._req is not None else None  # noqa: SLF001
            if transport is not None and transport.get_write_buffer_size() > SEND_BUFFER_LIMIT:
                self.skipped += 1
                continue
            state["control"] = self.handler.control_view(client)
            try:
                await ws.send_str(json.dumps(state, separators=(",", ":")))
                self.sent += 1
            except (ConnectionError, RuntimeError):
                pass


__all__ = ["Handler", "LOOPBACK_NAMES", "SEND_BUFFER_LIMIT", "StationServer"]
