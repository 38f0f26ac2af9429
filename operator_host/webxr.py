"""`--input webxr`: serves the WebXR page and a WebSocket the headset streams both controllers on.

HTTP on localhost (a secure context already), HTTPS with a self-signed certificate for a LAN.
aiohttp runs in one background thread with its own event loop; the operator's loop reads the
newest controller state with read() and hands back what to show with feedback(), which is sent to
every page at 10 Hz: {"type": "status", "vehicle_online", "mode", "failsafe", "position_enu_m", ...}.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import ssl
import threading
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from aiohttp import WSMsgType, web

from operator_host.controller import ControllerState
from operator_host.ingest import GateLimits, InputGate, TokenBucket
from operator_host.sources import Feedback, InputSource
from operator_host.tls import default_directory, ensure_self_signed, local_names

STATUS_PERIOD_S = 0.1
WEB_FILES = {"/": ("index.html", "text/html"), "/app.js": ("app.js", "text/javascript")}
log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class WebConfig:
    host: str = "127.0.0.1"
    port: int = 8080  # 0: any free port
    https: bool = False
    certificate: Path | None = None  # with https: your own; default: a self-signed one, made once
    private_key: Path | None = None
    tls_directory: Path = dataclasses.field(default_factory=default_directory)
    gate: GateLimits = dataclasses.field(default_factory=GateLimits)


class WebXRSource(InputSource):
    name = "webxr"

    def __init__(self, config: WebConfig, clock: Callable[[], float]) -> None:
        self.config = config
        self.clock = clock
        self.gate = InputGate(config.gate)
        self.url = ""
        self._lock = threading.Lock()
        self._state: ControllerState | None = None
        self._status: dict[str, object] = {"type": "status", "vehicle_online": False}
        self._clients: set[web.WebSocketResponse] = set()
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._started = threading.Event()
        self._error: BaseException | None = None

    def connect(self) -> None:
        ssl_context = self._ssl_context() if self.config.https else None
        self._thread = threading.Thread(target=self._run, args=(ssl_context,), name="webxr", daemon=True)
        self._thread.start()
        self._started.wait(30.0)
        if self._error is not None:
            raise RuntimeError(
                f"cannot serve the WebXR page on {self.config.host}:{self.config.port}: {self._error}"
            )
        log.info("WebXR page: open %s in the headset's browser, then Enter VR", self.url)
        if self.config.host in ("0.0.0.0", "::"):
            port = self.url.rsplit(":", 1)[1]
            others = [n for n in local_names("") if n not in ("localhost", "127.0.0.1", "::1")]
            log.info(
                "from another machine: %s",
                ", ".join(f"{self.url.split(':')[0]}://{n}:{port}" for n in others),
            )
        if not self.config.https and self.config.host not in ("127.0.0.1", "localhost", "::1"):
            log.warning("plain http off localhost: browsers allow WebXR only over https; add --https")

    def read(self, now_s: float) -> ControllerState | None:
        with self._lock:
            return self._state

    def feedback(self, feedback: Feedback) -> None:
        status = {"type": "status", **dataclasses.asdict(feedback), "input": self.gate.stats.as_json()}
        with self._lock:
            self._status = status

    def close(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None

    def _ssl_context(self) -> ssl.SSLContext:
        config = self.config
        if config.certificate is not None and config.private_key is not None:
            certificate, key = config.certificate, config.private_key
        else:
            certificate, key = ensure_self_signed(config.tls_directory, local_names(config.host))
        context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
        context.load_cert_chain(certificate, key)
        return context

    def _run(self, ssl_context: ssl.SSLContext | None) -> None:
        try:
            asyncio.run(self._serve(ssl_context))
        except BaseException as error:  # reported to connect(), or logged if it fails later
            self._error = error
            self._started.set()
            log.error("WebXR server stopped: %s", error)

    async def _serve(self, ssl_context: ssl.SSLContext | None) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        app = web.Application()
        app.router.add_get("/ws", self._websocket)
        for route in WEB_FILES:
            app.router.add_get(route, self._file)
        runner = web.AppRunner(app, access_log=None, handle_signals=False)
        await runner.setup()
        site = web.TCPSite(runner, self.config.host, self.config.port, ssl_context=ssl_context)
        try:
            await site.start()
        except OSError as error:
            await runner.cleanup()
            self._error = error
            self._started.set()
            return
        port = runner.addresses[0][1]
        scheme = "https" if ssl_context is not None else "http"
        host = "localhost" if self.config.host in ("127.0.0.1", "::1") else self.config.host
        self.url = f"{scheme}://{host}:{port}/"
        self._started.set()
        broadcaster = asyncio.create_task(self._broadcast())
        await self._stop.wait()
        broadcaster.cancel()
        for client in list(self._clients):
            await client.close()
        await runner.cleanup()

    async def _file(self, request: web.Request) -> web.Response:
        name, content_type = WEB_FILES[request.path]
        body = (resources.files("operator_host") / "web" / name).read_bytes()
        return web.Response(body=body, content_type=content_type, headers={"Cache-Control": "no-store"})

    async def _broadcast(self) -> None:
        while True:
            await asyncio.sleep(STATUS_PERIOD_S)
            with self._lock:
                status = self._status
            for client in list(self._clients):
                if not client.closed:
                    with contextlib.suppress(ConnectionError):
                        await client.send_json(status)

    async def _websocket(self, request: web.Request) -> web.WebSocketResponse:
        socket = web.WebSocketResponse(max_msg_size=1 << 20, heartbeat=10.0)
        await socket.prepare(request)
        self._clients.add(socket)
        peer = request.remote or "?"
        log.info("WebXR page connected from %s (%d open)", peer, len(self._clients))
        bucket = self.gate.bucket()
        try:
            async for message in socket:
                if message.type in (WSMsgType.TEXT, WSMsgType.BINARY):
                    self._ingest(message.data, bucket)
                elif message.type == WSMsgType.ERROR:
                    self.gate.reject("too_large", f"connection dropped: {socket.exception()}")
        finally:
            self._clients.discard(socket)
            log.info("WebXR page from %s disconnected (%d open)", peer, len(self._clients))
        return socket

    def _ingest(self, data: str | bytes, bucket: TokenBucket) -> None:
        result = self.gate.offer(data, self.clock(), bucket)
        if isinstance(result, ControllerState):
            with self._lock:
                self._state = result
        elif isinstance(result, dict):
            log.info("WebXR page says hello: %s", str(result.get("agent", ""))[:200])
