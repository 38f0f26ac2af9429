"""`--input webxr`: serves the pilot's page, which streams both controllers over a WebSocket and
draws the avatar (the robot in its world) in the headset and in a flat browser tab.

HTTP on localhost (a secure context already), HTTPS with a self-signed certificate for a LAN.
aiohttp runs in one background thread with its own event loop; the operator's loop reads the
newest controller state with read() and hands back what to show with feedback().

Page → operator: JSON text, validated by operator_host/ingest.py. Operator → page: binary msgpack
frames, each a map `{"n": batch number, "sent_ns": operator wall clock, "frames": {key: message}}`
holding the newest message of each key that changed since the previous batch: the sim's state
(`vehicle/pose`, `arm/joints`, `world/objects`, `vehicle/status`) as it came off the bus, the
model and world (`vehicle/model`, `world/description`), and the operator's own `operator/status`
(25 Hz). The page says how many frames it has received in every message it sends; once a frame
sent IN_FLIGHT_S ago is still unacknowledged, nothing more is sent until it is, and what changes
meanwhile replaces what waits, so a page that falls behind gets the newest state, never a queue.

The page's libraries (three.js, urdf-loader, @msgpack/msgpack, the controller models) are served
from the node_modules that `make setup` installs (npm ci); without them the page shows its status
view only, and operator-host says so at start-up.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import logging
import ssl
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import msgpack
from aiohttp import WSMsgType, web

from operator_host.config import WebConfig
from operator_host.controller import ControllerState
from operator_host.ingest import InputGate, PageMessage, TokenBucket
from operator_host.sources import Feedback, InputSource
from operator_host.tls import ensure_self_signed, local_names

OPERATOR_STATUS_KEY = "operator/status"
IN_FLIGHT_S = 0.25  # a page that has not acknowledged a frame sent this long ago gets no more until it does
WEB_FILES = {
    "/": ("index.html", "text/html"),
    "/app.js": ("app.js", "text/javascript"),
    "/avatar.js": ("avatar.js", "text/javascript"),
    "/hud.js": ("hud.js", "text/javascript"),
}
# URL prefix → folder under node_modules: only these are served.
WEB_MODULES = {
    "/vendor/three/build": "three/build",
    "/vendor/three/examples/jsm": "three/examples/jsm",
    "/vendor/urdf-loader": "urdf-loader/src",
    "/vendor/msgpack": "@msgpack/msgpack/dist.esm",
    "/vendor/input-profiles": "@webxr-input-profiles/assets/dist/profiles",
}
REQUIRED_MODULE_FILES = (
    "three/build/three.module.js",
    "urdf-loader/src/URDFLoader.js",
    "@msgpack/msgpack/dist.esm/index.mjs",
)
INSTALL_HINT = "run `make setup` in the repository (npm ci), or pass --web-modules DIR"
log = logging.getLogger(__name__)


def has_web_modules(folder: Path) -> bool:
    return all((folder / name).is_file() for name in REQUIRED_MODULE_FILES)


def find_web_modules(given: Path | None = None) -> Path | None:
    """The node_modules holding the page's libraries: the one given, else the working directory's,
    else the one beside the installed package (a source checkout); None if none has them."""
    if given is not None:
        return given if has_web_modules(given) else None
    for folder in (Path.cwd() / "node_modules", Path(__file__).resolve().parents[1] / "node_modules"):
        if has_web_modules(folder):
            return folder
    return None


@dataclass(slots=True, eq=False)
class _Page:
    """One connected page: what waits to be sent to it, and the frames it has not acknowledged."""

    socket: web.WebSocketResponse
    pending: dict[str, bytes | str]  # bytes: a msgpack message; str: a JSON text frame (status view)
    wake: asyncio.Event = field(default_factory=asyncio.Event)
    sent: int = 0
    unacknowledged: deque[tuple[int, float]] = field(default_factory=deque)  # (number, sent at, s)

    def take(self, received: int | None) -> None:
        """The page has received `received` frames (None: it did not say)."""
        if received is None:
            return
        while self.unacknowledged and self.unacknowledged[0][0] <= received:
            self.unacknowledged.popleft()
        if self.pending:
            self.wake.set()

    def behind(self, now_s: float) -> bool:
        return bool(self.unacknowledged) and now_s - self.unacknowledged[0][1] > IN_FLIGHT_S

    def sending(self) -> int:
        """The next frame's number, counted as in flight from now."""
        self.sent += 1
        self.unacknowledged.append((self.sent, time.monotonic()))
        return self.sent


def encode_batch(number: int, frames: dict[str, bytes]) -> bytes:
    """One operator → page frame; each message's msgpack bytes are spliced in as they are."""
    packer = msgpack.Packer(use_bin_type=True)

    def pack(value: object) -> bytes:
        return bytes(packer.pack(value))

    head = bytes(packer.pack_map_header(3)) + pack("n") + pack(number)
    head += pack("sent_ns") + pack(time.time_ns())
    body = b"".join(pack(key) + payload for key, payload in frames.items())
    return head + pack("frames") + bytes(packer.pack_map_header(len(frames))) + body


class WebXRSource(InputSource):
    name = "webxr"

    def __init__(self, config: WebConfig, clock: Callable[[], float]) -> None:
        self.config = config
        self.clock = clock
        self.gate = InputGate(config.gate)
        self.url = ""
        self.modules = find_web_modules(config.modules)
        self.draws_state = self.modules is not None
        self._lock = threading.Lock()
        self._state: ControllerState | None = None
        self._latest: dict[str, bytes | str] = {}  # loop thread only: what a page joining now is sent
        self._pages: set[_Page] = set()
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
        if self.modules is None:
            where = f" in {self.config.modules}" if self.config.modules is not None else ""
            log.warning(
                "the page's 3D avatar needs three.js and urdf-loader, not found%s: %s; "
                "until then the page shows its status view only",
                where,
                INSTALL_HINT,
            )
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
        status = {
            **dataclasses.asdict(feedback),
            "input": self.gate.stats.as_json(),
            "settings": self.config.page_settings,
        }
        if self.draws_state:
            self.show_state(OPERATOR_STATUS_KEY, msgpack.packb(status, use_bin_type=True))
        else:  # the status view only: JSON text, which the page reads without its libraries
            self.show_state(OPERATOR_STATUS_KEY, json.dumps({"type": "status", **status}))

    def show_state(self, key: str, payload: bytes | str) -> None:
        """Hand a message (msgpack map) to every page; any thread. Only the newest per key is kept."""
        loop = self._loop
        if loop is not None:
            with contextlib.suppress(RuntimeError):  # the loop has closed: nobody to show it to
                loop.call_soon_threadsafe(self._put, key, payload)

    def close(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None

    def _put(self, key: str, payload: bytes | str) -> None:
        self._latest[key] = payload
        for page in self._pages:
            page.pending[key] = payload
            page.wake.set()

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

    def _app(self) -> web.Application:
        app = web.Application()
        app.router.add_get("/ws", self._websocket)
        for route in WEB_FILES:
            app.router.add_get(route, self._file)
        if self.modules is not None:
            for prefix, folder in WEB_MODULES.items():
                if (self.modules / folder).is_dir():
                    app.router.add_static(prefix, self.modules / folder, follow_symlinks=False)
        return app

    async def _serve(self, ssl_context: ssl.SSLContext | None) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        runner = web.AppRunner(self._app(), access_log=None, handle_signals=False)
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
        await self._stop.wait()
        for page in list(self._pages):
            await page.socket.close()
        await runner.cleanup()

    async def _file(self, request: web.Request) -> web.Response:
        name, content_type = WEB_FILES[request.path]
        body = (resources.files("operator_host") / "web" / name).read_bytes()
        return web.Response(body=body, content_type=content_type, headers={"Cache-Control": "no-store"})

    async def _send(self, page: _Page) -> None:
        """Send what waits whenever something new came, unless the page is behind (see IN_FLIGHT_S)."""
        while not page.socket.closed:
            await page.wake.wait()
            page.wake.clear()
            if not page.pending or page.behind(time.monotonic()):
                continue  # an acknowledgement (take) wakes this again
            waiting, page.pending = page.pending, {}
            frames = {key: payload for key, payload in waiting.items() if isinstance(payload, bytes)}
            with contextlib.suppress(ConnectionError):
                for text in (payload for payload in waiting.values() if isinstance(payload, str)):
                    page.sending()
                    await page.socket.send_str(text)
                if frames:
                    await page.socket.send_bytes(encode_batch(page.sending(), frames))

    async def _websocket(self, request: web.Request) -> web.WebSocketResponse:
        socket = web.WebSocketResponse(max_msg_size=1 << 20, heartbeat=10.0)
        await socket.prepare(request)
        page = _Page(socket, dict(self._latest))
        page.wake.set()
        self._pages.add(page)
        sender = asyncio.create_task(self._send(page))
        peer = request.remote or "?"
        log.info("WebXR page connected from %s (%d open)", peer, len(self._pages))
        bucket = self.gate.bucket()
        try:
            async for message in socket:
                if message.type in (WSMsgType.TEXT, WSMsgType.BINARY):
                    offered = self._ingest(message.data, bucket)
                    if offered is not None:
                        page.take(offered.received_batches)
                elif message.type == WSMsgType.ERROR:
                    self.gate.reject("too_large", f"connection dropped: {socket.exception()}")
        finally:
            sender.cancel()
            self._pages.discard(page)
            log.info("WebXR page from %s disconnected (%d open)", peer, len(self._pages))
        return socket

    def _ingest(self, data: str | bytes, bucket: TokenBucket) -> PageMessage | None:
        offered = self.gate.offer(data, self.clock(), bucket)
        if offered is not None and offered.state is not None:
            with self._lock:
                self._state = offered.state
        elif offered is not None and offered.kind == "hello":
            log.info("WebXR page says hello: %s", offered.agent)
        return offered
