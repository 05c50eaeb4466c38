"""The console's web side: an aiohttp app in a thread of its own, with its own asyncio loop.

    server = ConsoleServer(host, port, token, handler, hello)
    port = server.start()            # OSError when the address cannot be bound
    server.push_frame(jpeg, header)  # from any thread: the newest frame, to every browser
    server.push_state(state)         # from any thread: the newest state (a dict), likewise
    server.stop()

Routes: `/` (index.html), `/static/NAME` for the named files of STATIC only (nothing is looked
up on disk from a request's path, so no path can leave static/), `/ws` (the WebSocket).

Access: every request, the WebSocket's too, needs `?token=TOKEN` when the server has a token
(the node gives it one whenever it is bound off loopback). Without a token the Host header must
name a loopback address, so a rebinding DNS name cannot reach a loopback console. The WebSocket
also checks Origin: a browser's page from another site must not drive the robot through the
operator's browser (clients that send no Origin are not browsers and need the token anyway).
Pages are sent with a content security policy and may not be framed.

WebSocket protocol (text frames are JSON objects with a "type"):
  page -> node   {"type": "keys", "held": ["i", ...]}    on every change and every ~100 ms
                 (the first one on open: keys it names move nothing until released and
                 pressed again; nor do a first gamepad message's, until it asks for zero)
                 {"type": "gamepad", "axes": [...], "buttons": [...]}  raw Gamepad API values
                 ({"axes": [], "buttons": []}: no gamepad)
                 {"type": "episode", "key": "next" | "discard" | "pause" | "quit"}
  node -> page   {"type": "hello", ...}  once: the key map, the keys bound, the limits
                 {"type": "state", ...}  the graph as the node sees it, ~10 Hz
                 {"type": "error", "field": F, "message": M}  a refused message; the
                 connection stays open
                 binary: 4-byte big-endian header length, a JSON header (seq, sec, nanosec,
                 width, height, rx: the node's receipt time), the JPEG bytes
Each browser gets the newest frame and state only: a slow one skips frames, it never builds a
queue, and each frame is encoded once (by the node), whoever watches.
"""

import asyncio
import contextlib
import ipaddress
import json
import math
import secrets
import struct
import threading
from importlib import resources

from aiohttp import WSMsgType, web

from dart_interface.keys import EPISODE_KEYS

__all__ = [
    "MAX_MESSAGE",
    "STATIC",
    "ConsoleServer",
    "ProtocolError",
    "is_loopback",
    "pack_frame",
    "parse_message",
]

STATIC = {  # the only files served: name -> content type
    "console.js": "text/javascript",
    "console.css": "text/css",
}
MAX_MESSAGE = 2048  # bytes: a larger text message is refused with an error, the socket stays
WS_MAX_MSG_SIZE = 16384  # bytes: aiohttp closes a socket (1009) above this
MAX_KEYS, MAX_AXES, MAX_BUTTONS = 16, 16, 32
HEADERS = {
    "Content-Security-Policy": "default-src 'self'; img-src 'self' blob: data:; "
    "connect-src 'self'; frame-ancestors 'none'",
    "X-Frame-Options": "DENY",
    "X-Content-Type-Options": "nosniff",
    "Cache-Control": "no-store",
    "Referrer-Policy": "no-referrer",
}


class ProtocolError(ValueError):
    """A refused page message: `field` names what is wrong."""

    def __init__(self, field: str, message: str):
        super().__init__(message)
        self.field = field


def is_loopback(host: str) -> bool:
    """Whether binding `host` (or a Host header's name) stays on this machine."""
    host = host.strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _numbers(value, field: str, most: int, low: float, high: float) -> list[float]:
    if not isinstance(value, list) or len(value) > most:
        raise ProtocolError(field, f"{field} must be a list of at most {most} numbers; "
                                   f"got {_short(value)}")  # fmt: skip
    out = []
    for i, v in enumerate(value):
        if isinstance(v, bool):
            v = float(v)
        if not isinstance(v, int | float) or not math.isfinite(v) or not low <= v <= high:
            raise ProtocolError(field, f"{field}[{i}] must be a number in [{low}, {high}]; "
                                       f"got {_short(v)}")  # fmt: skip
        out.append(float(v))
    return out


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def parse_message(text: str) -> dict:
    """A page message, checked; ProtocolError naming the field otherwise."""
    if len(text.encode()) > MAX_MESSAGE:
        raise ProtocolError("message", f"message must be at most {MAX_MESSAGE} bytes; "
                                       f"got {len(text.encode())}")  # fmt: skip
    try:
        msg = json.loads(text)
    except json.JSONDecodeError as err:
        raise ProtocolError("message", f"message must be a JSON object: {err}") from None
    if not isinstance(msg, dict):
        raise ProtocolError("message", f"message must be a JSON object; got {_short(msg)}")
    kind = msg.get("type")
    if kind == "keys":
        held = msg.get("held")
        if (not isinstance(held, list) or len(held) > MAX_KEYS
                or not all(isinstance(k, str) and 1 <= len(k) <= 8 for k in held)):  # fmt: skip
            raise ProtocolError("held", f"held must be a list of at most {MAX_KEYS} key names "
                                        f"(KeyboardEvent.key); got {_short(held)}")  # fmt: skip
        return {"type": "keys", "held": held}
    if kind == "gamepad":
        return {
            "type": "gamepad",
            "axes": _numbers(msg.get("axes"), "axes", MAX_AXES, -1.0, 1.0),
            "buttons": _numbers(msg.get("buttons"), "buttons", MAX_BUTTONS, 0.0, 1.0),
        }
    if kind == "episode":
        key = msg.get("key")
        if key not in EPISODE_KEYS:
            raise ProtocolError("key", f"key must be one of {list(EPISODE_KEYS)}; "
                                       f"got {_short(key)}")  # fmt: skip
        return {"type": "episode", "key": key}
    raise ProtocolError("type", f"type must be one of ['keys', 'gamepad', 'episode']; "
                                f"got {_short(kind)}")  # fmt: skip


def pack_frame(jpeg: bytes, header: dict) -> bytes:
    """One binary frame: header length (4 bytes, big-endian), JSON header, JPEG."""
    head = json.dumps(header, separators=(",", ":")).encode()
    return struct.pack(">I", len(head)) + head + jpeg


class _Client:
    """One browser: its socket, and the newest frame and state it has not been sent yet."""

    def __init__(self, number: int, ws: web.WebSocketResponse):
        self.number = number
        self.ws = ws
        self.frame: bytes | None = None
        self.state: str | None = None
        self.replies: list[str] = []
        self.wake = asyncio.Event()


class ConsoleServer:
    """The app, served from a thread of its own. `handler` is called on that thread:

    handler.connected(client) -> dict (the hello), handler.message(client, msg) (a parsed
    page message; ProtocolError to refuse it), handler.disconnected(client); `client` is an
    int, unique per connection. They must be thread-safe towards the node.
    """

    def __init__(self, host: str, port: int, token: str, handler, *, title: str = "console"):
        self.host, self.port, self.token = host, port, token
        self.handler = handler
        self.title = title
        self.loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._runner: web.AppRunner | None = None
        self._clients: dict[int, _Client] = {}
        self._count = 0
        self._page = resources.files(__package__).joinpath("static", "index.html").read_text()
        self._static = {n: resources.files(__package__).joinpath("static", n).read_bytes()
                        for n in STATIC}  # fmt: skip

    # --- life cycle (the node's thread) ---------------------------------------------------
    def start(self, timeout: float = 10.0) -> int:
        """Bind and serve; the port bound. OSError (the reason) when it cannot bind."""
        ready = threading.Event()
        failure: list[BaseException] = []

        def run():
            loop = asyncio.new_event_loop()
            self.loop = loop
            try:
                loop.run_until_complete(self._start())
            except BaseException as err:  # bind errors go back to start()
                failure.append(err)
                ready.set()
                loop.close()
                return
            ready.set()
            try:
                loop.run_forever()
            finally:
                loop.run_until_complete(self._runner.cleanup())
                loop.close()

        self._thread = threading.Thread(target=run, name="console-web", daemon=True)
        self._thread.start()
        if not ready.wait(timeout):
            raise OSError(f"the web server did not start within {timeout} s")
        if failure:
            raise failure[0]
        return self.port

    async def _start(self) -> None:
        app = web.Application(middlewares=[self._guard])
        app.router.add_get("/", self._index)
        app.router.add_get("/static/{name}", self._file)
        app.router.add_get("/ws", self._socket)
        self._runner = web.AppRunner(app, access_log=None, handle_signals=False,
                                     shutdown_timeout=1.0)  # fmt: skip
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        await site.start()
        self.port = self._runner.addresses[0][1]

    def stop(self, timeout: float = 5.0) -> None:
        """Close every socket and stop serving. Idempotent."""
        if self.loop is None or self._thread is None or not self._thread.is_alive():
            return

        async def close_all():
            for client in list(self._clients.values()):
                with contextlib.suppress(Exception):
                    await client.ws.close(code=1001, message=b"console stopped")

        with contextlib.suppress(Exception):
            asyncio.run_coroutine_threadsafe(close_all(), self.loop).result(timeout)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(timeout)

    @property
    def clients(self) -> int:
        return len(self._clients)

    # --- data out (any thread) ------------------------------------------------------------
    def push_frame(self, frame: bytes) -> None:
        """A packed frame (pack_frame) for every browser; each keeps only the newest."""
        if self.loop is not None and self._clients:
            self.loop.call_soon_threadsafe(self._offer, "frame", frame)

    def push_state(self, state: dict) -> None:
        if self.loop is not None and self._clients:
            text = json.dumps({"type": "state", **state}, separators=(",", ":"))
            self.loop.call_soon_threadsafe(self._offer, "state", text)

    def _offer(self, slot: str, data) -> None:
        for client in self._clients.values():
            setattr(client, slot, data)
            client.wake.set()

    # --- requests (the server's thread) ---------------------------------------------------
    @web.middleware
    async def _guard(self, request: web.Request, handler):
        if self.token:
            given = request.query.get("token", "")
            if not secrets.compare_digest(given.encode(), self.token.encode()):
                raise web.HTTPForbidden(
                    text="403: this console needs its token: open the URL the console node "
                    "logged (...?token=...)\n"
                )
        elif not is_loopback(request.url.host or ""):
            raise web.HTTPForbidden(text=f"403: Host {request.host!r} is not a loopback "
                                         "address; this console has no token\n")  # fmt: skip
        response = await handler(request)
        if not response.prepared:  # a WebSocket's headers went out with its handshake
            response.headers.update(HEADERS)
        return response

    def _query(self) -> str:
        return f"?token={self.token}" if self.token else ""

    async def _index(self, request: web.Request) -> web.Response:
        page = self._page.replace("{{QUERY}}", self._query()).replace("{{TITLE}}", self.title)
        return web.Response(text=page, content_type="text/html")

    async def _file(self, request: web.Request) -> web.Response:
        name = request.match_info["name"]
        if name not in STATIC:
            raise web.HTTPNotFound(text=f"404: no static file {name!r}; "
                                        f"there are {sorted(STATIC)}\n")  # fmt: skip
        return web.Response(body=self._static[name], content_type=STATIC[name])

    async def _socket(self, request: web.Request) -> web.WebSocketResponse:
        origin = request.headers.get("Origin")
        if origin is not None and origin != f"http://{request.host}":
            raise web.HTTPForbidden(text=f"403: WebSocket Origin {origin!r} is not this "
                                         f"console's (http://{request.host})\n")  # fmt: skip
        ws = web.WebSocketResponse(max_msg_size=WS_MAX_MSG_SIZE, heartbeat=5.0)
        await ws.prepare(request)
        self._count += 1
        client = _Client(self._count, ws)
        self._clients[client.number] = client
        sender = asyncio.get_running_loop().create_task(self._sender(client))
        try:
            hello = self.handler.connected(client.number)
            client.replies.append(json.dumps({"type": "hello", **hello}))
            client.wake.set()
            async for msg in ws:
                self._receive(client, msg)
        finally:
            del self._clients[client.number]
            sender.cancel()
            self.handler.disconnected(client.number)
        return ws

    def _receive(self, client: _Client, msg) -> None:
        try:
            if msg.type != WSMsgType.TEXT:
                raise ProtocolError("message", "message must be a text frame holding a JSON "
                                               f"object; got {msg.type.name}")  # fmt: skip
            self.handler.message(client.number, parse_message(msg.data))
        except ProtocolError as err:
            client.replies.append(json.dumps({"type": "error", "field": err.field,
                                              "message": str(err)}))  # fmt: skip
            del client.replies[:-8]  # a flood of bad messages never builds a queue
            client.wake.set()

    async def _sender(self, client: _Client) -> None:
        ws = client.ws
        with contextlib.suppress(ConnectionError, asyncio.CancelledError, RuntimeError):
            while not ws.closed:
                await client.wake.wait()
                client.wake.clear()
                replies, client.replies = client.replies, []
                for text in replies:
                    await ws.send_str(text)
                state, client.state = client.state, None
                if state is not None:
                    await ws.send_str(state)
                frame, client.frame = client.frame, None
                if frame is not None:
                    await ws.send_bytes(frame)
