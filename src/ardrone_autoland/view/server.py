"""The view's HTTP server (aiohttp), on the mission's own event loop.

Routes: ``/`` the page, ``/static/<file>`` its script and style, ``/ws`` the live stream
(JSON state at most ``state_hz`` a second and binary frames, newest only),
``/api/state`` the current numbers, ``/api/command`` Land now / Emergency (only with
``control``), and for a recorded flight ``/api/flight`` and ``/api/frame/<n>``.

A client cannot hold the landing up: each has one sender task that looks at the newest
state and frame when it is ready (no queue per client), every send has a deadline after
which the client is closed, the number of clients is capped, incoming messages are
limited to a few bytes and ignored, and each socket's write buffer is bounded.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import ipaddress
import json
import secrets
import socket
from collections.abc import Callable
from importlib import resources
from typing import Any, Literal

import structlog
from aiohttp import WSMsgType, web

from ardrone_autoland import clock
from ardrone_autoland.view.hub import LiveHub
from ardrone_autoland.view.replay import ReplayData

log = structlog.get_logger(__name__)

Action = Literal["land", "emergency"]
ACTIONS: tuple[Action, ...] = ("land", "emergency")

STATIC_FILES = {
    "view.js": "text/javascript",
    "view.css": "text/css",
}
TOKEN_HEADER = "X-Autoland-Token"
_CONFIG_MARK = "<!--VIEW_CONFIG-->"


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _asset(name: str) -> str:
    return resources.files("ardrone_autoland.view").joinpath("static", name).read_text("utf-8")


class ViewServer:
    """Serve the live view (``hub``) or a recorded flight (``replay``)."""

    def __init__(
        self,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        hub: LiveHub | None = None,
        replay: ReplayData | None = None,
        control: bool = False,
        on_command: Callable[[Action], object] | None = None,
        record_event: Callable[..., None] | None = None,
        page_info: dict[str, Any] | None = None,
        max_clients: int = 100,
        send_timeout_s: float = 2.0,
        writer_limit_bytes: int = 128 * 1024,
    ) -> None:
        if (hub is None) == (replay is None):
            raise ValueError("a view serves either a live hub or a replay")
        if control and on_command is None:
            raise ValueError("control needs an on_command callback")
        self.host = host
        self.port = port
        self.hub = hub
        self.replay = replay
        self.control = control
        self.on_command = on_command
        self.record_event = record_event
        self.max_clients = max_clients
        self.send_timeout_s = send_timeout_s
        self.writer_limit_bytes = writer_limit_bytes
        self.token = secrets.token_urlsafe(24)
        self.page_info = page_info or {}
        self.commands: list[tuple[float, Action]] = []
        self.clients_refused = 0
        self.clients_dropped = 0
        self._sockets: dict[web.WebSocketResponse, asyncio.BaseTransport | None] = {}
        self._runner: web.AppRunner | None = None
        self._page = self._render_page()
        self.url = ""

    # -- lifecycle ----------------------------------------------------------------------

    async def start(self) -> str:
        app = web.Application(client_max_size=4096, middlewares=[self._host_check])
        app.router.add_get("/", self._index)
        app.router.add_get("/static/{name}", self._static)
        app.router.add_get("/favicon.ico", self._no_icon)
        app.router.add_get("/api/state", self._state)
        app.router.add_post("/api/command", self._command)
        if self.hub is not None:
            app.router.add_get("/ws", self._ws)
        else:
            app.router.add_get("/api/flight", self._flight)
            app.router.add_get("/api/frame/{n}", self._frame)
        self._runner = web.AppRunner(
            app, handle_signals=False, access_log=None, shutdown_timeout=1.0
        )
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        await site.start()
        server = site._server
        sockets = getattr(server, "sockets", None) or []
        if sockets:
            self.port = int(sockets[0].getsockname()[1])
        shown = f"[{self.host}]" if ":" in self.host else self.host
        self.url = f"http://{shown}:{self.port}/"
        if self.hub is not None:
            self.hub.start()
        log.info("view_serving", url=self.url, control=self.control)
        return self.url

    async def close(self, final: dict[str, Any] | None = None, *, linger_s: float = 0.3) -> None:
        """Tell the clients how it ended (live), give them ``linger_s`` to get it, stop."""
        if self.hub is not None:
            self.hub.final = final
            self.hub.version += 1
            self.hub._notify()
            await asyncio.sleep(linger_s)
            await self.hub.close(final)
        # Close handshakes in their own tasks: one with a client that stopped reading
        # waits on a full buffer, and is cut off instead (never awaited from here).
        closing = [asyncio.create_task(_close_quietly(ws)) for ws in self._sockets]
        if closing:
            _, stuck = await asyncio.wait(closing, timeout=0.5)
            for task in stuck:
                task.cancel()
            for ws, transport in self._sockets.items():
                if not ws.closed and isinstance(transport, asyncio.Transport):
                    transport.abort()
            await asyncio.gather(*closing, return_exceptions=True)
        if self._runner is not None:
            await self._runner.cleanup()
            self._runner = None

    async def __aenter__(self) -> ViewServer:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # -- middleware ---------------------------------------------------------------------

    @web.middleware
    async def _host_check(
        self, request: web.Request, handler: Callable[[web.Request], Any]
    ) -> web.StreamResponse:
        # On loopback, a page from elsewhere that renamed itself to 127.0.0.1 (DNS
        # rebinding) must not read the view or send commands: the Host must be ours.
        if is_loopback(self.host):
            host = (request.host or "").rsplit(":", 1)[0].strip("[]")
            if not is_loopback(host):
                raise web.HTTPForbidden(text="unexpected Host header")
        response: web.StreamResponse = await handler(request)
        return response

    # -- pages --------------------------------------------------------------------------

    def _render_page(self) -> str:
        config = {
            "mode": "live" if self.hub is not None else "replay",
            "control": self.control,
            "token": self.token if self.control else None,
            **self.page_info,
        }
        # JSON inside <script>: "</" is escaped so no value can close the tag.
        text = json.dumps(config).replace("</", "<\\/")
        return _asset("index.html").replace(_CONFIG_MARK, text)

    async def _index(self, request: web.Request) -> web.Response:
        return web.Response(
            text=self._page,
            content_type="text/html",
            headers={"Cache-Control": "no-store", "Content-Security-Policy": _CSP},
        )

    async def _static(self, request: web.Request) -> web.Response:
        name = request.match_info["name"]
        if name not in STATIC_FILES:
            raise web.HTTPNotFound()
        return web.Response(text=_asset(name), content_type=STATIC_FILES[name])

    async def _no_icon(self, request: web.Request) -> web.Response:
        return web.Response(status=204)

    async def _state(self, request: web.Request) -> web.Response:
        if self.hub is not None:
            return web.Response(text=self.hub.state_json(), content_type="application/json")
        assert self.replay is not None
        snaps = self.replay.timeline["snapshots"]
        return web.json_response(snaps[-1] if snaps else {})

    # -- commands -----------------------------------------------------------------------

    async def _command(self, request: web.Request) -> web.Response:
        if not self.control or self.on_command is None:
            raise web.HTTPForbidden(text="read-only view: start with --view-control")
        token = request.headers.get(TOKEN_HEADER, "")
        if not hmac.compare_digest(token, self.token):
            raise web.HTTPForbidden(text="missing or wrong token")
        try:
            body = await request.json()
            action = body["action"]
        except (ValueError, KeyError, TypeError):
            raise web.HTTPBadRequest(text='expected {"action": "land" | "emergency"}') from None
        if action not in ACTIONS:
            raise web.HTTPBadRequest(text=f"unknown action {action!r}")
        if action == "emergency" and body.get("confirm") is not True:
            raise web.HTTPBadRequest(text="emergency needs confirm: true")
        now = clock.monotonic_s()
        self.commands.append((now, action))
        peer = request.remote or "?"
        if self.record_event is not None:
            self.record_event("event", now, event="view_command", action=action, peer=peer)
        log.warning("view_command", action=action, peer=peer)
        self.on_command(action)
        return web.json_response({"ok": True, "action": action})

    # -- live stream --------------------------------------------------------------------

    async def _ws(self, request: web.Request) -> web.StreamResponse:
        hub = self.hub
        assert hub is not None
        if len(self._sockets) >= self.max_clients or hub.closed:
            self.clients_refused += 1
            raise web.HTTPServiceUnavailable(text="too many viewers")
        ws = web.WebSocketResponse(
            heartbeat=10.0,
            max_msg_size=1024,
            compress=False,  # JPEG does not deflate; the state is small
            writer_limit=self.writer_limit_bytes,
        )
        await ws.prepare(request)
        sock = request.transport.get_extra_info("socket") if request.transport else None
        if sock is not None:
            # A small kernel buffer too: a client that stops reading is noticed within a
            # few frames (and dropped after send_timeout_s), not after megabytes.
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.writer_limit_bytes)
        self._sockets[ws] = request.transport
        hub.clients += 1
        sender = asyncio.create_task(
            self._send_loop(ws, hub, request.transport), name="view-client"
        )
        try:
            async for msg in ws:  # the page sends nothing we use; read to see it close
                if msg.type in (WSMsgType.ERROR, WSMsgType.CLOSE):
                    break
        finally:
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await sender
            hub.clients -= 1
            self._sockets.pop(ws, None)
        return ws

    async def _send_loop(
        self, ws: web.WebSocketResponse, hub: LiveHub, transport: asyncio.BaseTransport | None
    ) -> None:
        cursors: dict[str, int] = {}
        sent_version = -1
        sent_frame = -1
        last_state_s = -1e9
        loop = asyncio.get_running_loop()
        try:
            while not ws.closed:
                if hub.jpeg is not None and hub.jpeg_seq != sent_frame:
                    sent_frame = hub.jpeg_seq
                    message = hub.jpeg
                    async with asyncio.timeout(self.send_timeout_s):
                        await ws.send_bytes(message)
                due = loop.time() - last_state_s >= 0.9 * hub.state_period_s
                if hub.version != sent_version and (due or hub.closed):
                    sent_version = hub.version
                    last_state_s = loop.time()
                    text = hub.state_message(cursors)
                    async with asyncio.timeout(self.send_timeout_s):
                        await ws.send_str(text)
                if hub.closed:
                    await ws.close()
                    return
                await hub.wait_change()
        except TimeoutError:
            # Not reading: its buffer is full. Cut it off (a close handshake would wait on
            # the same full buffer), which also ends its read loop and frees its place.
            self.clients_dropped += 1
            log.info("view_client_dropped", reason="send timeout")
            if isinstance(transport, asyncio.Transport):
                transport.abort()
        except (ConnectionResetError, RuntimeError):
            with contextlib.suppress(Exception):
                await ws.close()

    # -- replay -------------------------------------------------------------------------

    async def _flight(self, request: web.Request) -> web.Response:
        assert self.replay is not None
        return web.json_response(self.replay.timeline)

    async def _frame(self, request: web.Request) -> web.Response:
        assert self.replay is not None
        try:
            n = int(request.match_info["n"])
            jpeg = self.replay.frames_jpeg[n]
        except (ValueError, IndexError):
            raise web.HTTPNotFound() from None
        return web.Response(
            body=jpeg, content_type="image/jpeg", headers={"Cache-Control": "max-age=3600"}
        )


async def _close_quietly(ws: web.WebSocketResponse) -> None:
    with contextlib.suppress(Exception):
        await ws.close()


# The page loads nothing from elsewhere and runs no inline script.
_CSP = (
    "default-src 'self'; img-src 'self' blob: data:; connect-src 'self' ws: wss:; "
    "script-src 'self'; style-src 'self'; frame-ancestors 'none'"
)
