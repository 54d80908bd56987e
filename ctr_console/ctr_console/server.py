"""The console's web server (aiohttp; no rclpy): the page, one WebSocket stream, and the control actions.

    GET  /              the page (static/index.html, console.js): nothing of the robot in it
    GET  /ws            the stream: JSON state (text) at state_rate_hz and the live view (binary JPEG) at up to
                        frame_rate_hz, a new frame only when there is one; the page sends its jog messages on it
    POST /api/mode      {"mode": "IDLE" | "ORIENT" | "ADVANCE"}     -> controller/set_mode (with the operator's x_T)
    POST /api/auto_orient                                         -> controller/auto_orient
    POST /api/estop     {"value": true | false}                   -> estop
    POST /api/vessel    {"start": [u, v], "end": [u, v]} [px]     -> x_T in frame O (ctr_console.geometry), sent
                                                                     with SetMode's vessel_direction
    GET  /api/state     the same JSON as the stream's (for tools and tests)

Every /ws and /api request passes ctr_console.access.authorize first (401 / 403 with the reason).  A malformed
message (not JSON, unknown type, NaN, out of range) is answered with its reason (HTTP 400, or an {"error": ...}
on the stream), counted by the backend and otherwise dropped; it never ends the stream or the server.

The backend is the node (ctr_console.console_node) or a test's stand-in, with: snapshot() -> dict;
frame() -> (sequence number, JPEG bytes) or None; set_mode(name), auto_orient(), set_vessel(start, end) ->
concurrent.futures.Future of (accepted, message); estop(value: bool); jog(message dict) (ValueError when bad);
dropped(cause).  The server runs in a thread of its own with its own asyncio loop (ConsoleServer).
"""
from __future__ import annotations

import asyncio
import json
import math
import threading
from pathlib import Path

from aiohttp import WSMsgType, web

from .access import authorize
from .jog import parse_message

STATIC = Path(__file__).resolve().parent / "static"
SERVICE_TIMEOUT_S = 3.0
MODES = ("IDLE", "ORIENT", "ADVANCE")


def to_json(obj) -> str:
    """JSON text of a snapshot, with every non-finite number as null (JSON has no NaN; a browser's JSON.parse
    refuses the NaN that json.dumps writes by default)."""
    def clean(o):
        if isinstance(o, float):
            return o if math.isfinite(o) else None
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [clean(v) for v in o]
        return o

    return json.dumps(clean(obj), allow_nan=False)


def _error(cls, text: str):
    """An aiohttp HTTP error (cls: HTTPBadRequest, HTTPUnauthorized, ...) with a JSON body {"error": text}."""
    return cls(text=json.dumps({"error": text}), content_type="application/json")


class _Handlers:
    """The request handlers of make_app's application, around one backend (module docstring)."""

    def __init__(self, backend, bind_host: str, token: str, state_rate_hz: float, frame_rate_hz: float):
        self.backend, self.bind_host, self.token = backend, bind_host, token
        self.state_rate_hz, self.frame_rate_hz = state_rate_hz, frame_rate_hz

    def check(self, request) -> None:
        d = authorize(self.bind_host, self.token, request.headers, request.query)
        if not d.ok:
            self.backend.dropped(f"http_{d.status}")
            raise _error(web.HTTPUnauthorized if d.status == 401 else web.HTTPForbidden, d.reason)

    async def body(self, request) -> dict:
        try:
            return parse_message(json.dumps({"type": "post", **(await request.json())}))
        except (ValueError, TypeError) as exc:
            self.backend.dropped("bad_request")
            raise _error(web.HTTPBadRequest, f"bad request: {exc}") from None

    @staticmethod
    async def answer(future):
        try:
            ok, text = await asyncio.wait_for(asyncio.wrap_future(future), SERVICE_TIMEOUT_S)
        except asyncio.TimeoutError:
            ok, text = False, f"no answer within {SERVICE_TIMEOUT_S:.0f} s"
        return web.json_response({"accepted": bool(ok), "message": text})

    async def index(self, request):
        return web.FileResponse(STATIC / "index.html")

    async def state(self, request):
        self.check(request)
        return web.Response(text=to_json(self.backend.snapshot()), content_type="application/json")

    async def mode(self, request):
        self.check(request)
        m = (await self.body(request)).get("mode")
        if m not in MODES:
            self.backend.dropped("bad_request")
            raise _error(web.HTTPBadRequest, f"mode must be one of {MODES}, got {m!r}")
        return await self.answer(self.backend.set_mode(m))

    async def auto_orient(self, request):
        self.check(request)
        return await self.answer(self.backend.auto_orient())

    async def estop(self, request):
        self.check(request)
        v = (await self.body(request)).get("value", True)
        if not isinstance(v, bool):
            raise _error(web.HTTPBadRequest, "value must be true or false")
        self.backend.estop(v)
        return web.json_response({"accepted": True, "message": f"estop {str(v).lower()} published"})

    async def vessel(self, request):
        self.check(request)
        b = await self.body(request)
        try:
            fut = self.backend.set_vessel(b.get("start"), b.get("end"))
        except (ValueError, TypeError) as exc:
            self.backend.dropped("bad_vessel_line")
            return web.json_response({"accepted": False, "message": str(exc)}, status=400)
        return await self.answer(fut)

    async def stream(self, request):
        self.check(request)
        # no permessage-deflate: the frames are JPEG already, and deflating them cost more than encoding them
        ws = web.WebSocketResponse(heartbeat=5.0, max_msg_size=16384, compress=False)
        await ws.prepare(request)
        sender = asyncio.ensure_future(_send_loop(ws, self.backend, self.state_rate_hz, self.frame_rate_hz))
        try:
            async for msg in ws:
                if msg.type == WSMsgType.BINARY:
                    self.backend.dropped("ws_not_text")
                    await ws.send_str(json.dumps({"error": "binary messages are not accepted on the stream"}))
                elif msg.type == WSMsgType.TEXT:      # close, error: the iteration ends by itself
                    await self.on_text(ws, msg.data)
        finally:
            sender.cancel()
            self.backend.jog({"type": "jog", "deadman": False})   # a closed page releases the deadman
        return ws

    async def on_text(self, ws, text) -> None:
        """One text message of the stream: a jog, else answered with the reason and counted."""
        try:
            m = parse_message(text)
            if m["type"] != "jog":
                raise ValueError(f"unknown message type {m['type']!r} on the stream (only 'jog')")
            self.backend.jog(m)
        except ValueError as exc:
            self.backend.dropped("ws_malformed")
            await ws.send_str(json.dumps({"error": str(exc)}))


def make_app(backend, bind_host: str, token: str, state_rate_hz: float = 10.0, frame_rate_hz: float = 10.0):
    """The aiohttp application (module docstring)."""
    if not (0 < state_rate_hz <= 50 and 0 < frame_rate_hz <= 30):
        raise ValueError("state_rate_hz must be in (0, 50] and frame_rate_hz in (0, 30] [Hz]")
    h = _Handlers(backend, bind_host, token, state_rate_hz, frame_rate_hz)
    app = web.Application(client_max_size=16384)
    app.add_routes([web.get("/", h.index), web.get("/ws", h.stream), web.get("/api/state", h.state),
                    web.post("/api/mode", h.mode), web.post("/api/auto_orient", h.auto_orient),
                    web.post("/api/estop", h.estop), web.post("/api/vessel", h.vessel),
                    web.static("/static", STATIC)])
    return app


async def _send_loop(ws, backend, state_rate_hz, frame_rate_hz):
    """State at state_rate_hz; a frame when a new one exists, at most frame_rate_hz; each send awaited, so a slow
    browser slows the stream down instead of queueing frames."""
    loop = asyncio.get_running_loop()
    last_seq, next_frame, period = None, 0.0, 1.0 / state_rate_hz
    while not ws.closed:
        t = loop.time()
        await ws.send_str(to_json(backend.snapshot()))
        if t >= next_frame:
            f = backend.frame()
            if f is not None and f[0] != last_seq:
                last_seq = f[0]
                await ws.send_bytes(f[1])
                next_frame = t + 1.0 / frame_rate_hz
        await asyncio.sleep(max(0.0, period - (loop.time() - t)))


class ConsoleServer:
    """make_app's application served on host:port by a thread of its own (start / stop)."""

    def __init__(self, app, host: str, port: int):
        self.app, self.host, self.port = app, host, int(port)
        self._loop = asyncio.new_event_loop()
        self._runner = None
        self._thread = threading.Thread(target=self._loop.run_forever, name="console-http", daemon=True)

    def start(self) -> None:
        """Bind and serve (OSError when the address is taken or cannot be bound)."""
        self._thread.start()
        asyncio.run_coroutine_threadsafe(self._start(), self._loop).result(timeout=10.0)

    async def _start(self):
        self._runner = web.AppRunner(self.app, access_log=None)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        await site.start()
        if self.port == 0:   # an ephemeral port (tests): the one the OS chose
            self.port = site._server.sockets[0].getsockname()[1]

    def stop(self) -> None:
        if self._runner is not None:
            asyncio.run_coroutine_threadsafe(self._runner.cleanup(), self._loop).result(timeout=10.0)
            self._runner = None
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=5.0)
