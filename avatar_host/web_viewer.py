"""The web viewer (`avatar-host --serve-web`): a second avatar in a child process, feeding Rerun's
own web server (`rerun --serve-web`, a grandchild: the page on PORT, its data over gRPC on PORT+1).

Rerun's gRPC server applies back-pressure: while any viewer stops reading, what is logged into it
waits, and so does the thread logging it. Measured with a SIGSTOPped browser: with the server in
the avatar (rr.GrpcServerSink), its processing p99 went to 1.2 s (max 1.8 s) over 25 s; with the
server in a child fed by rr.GrpcSink, the avatar logged nothing for 40 s once the server was held
up. So the web viewer gets its own avatar, subscribed to the vehicle like any other: when its
viewer is slow only it waits (its inboxes then drop their oldest messages, counted, and Zenoh never
waits for it), and the avatar that records (--save) does not notice. Both children are stopped
with the avatar, and the kernel sends them SIGTERM if their parent dies first.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib.util
import logging
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

from avatar_host.daemon import AvatarConfig
from schemas.runtime import ZenohOptions

DEFAULT_WEB_PORT = 9090  # the page; its data on the next port
DEFAULT_WEB_HOST = "127.0.0.1"  # loopback, as the other hosts' servers: 0.0.0.0 opens it to the LAN
# What the server keeps to replay to a viewer that connects later (the oldest data goes first; the
# robot, the world and the layout are kept). Rerun gives a quarter of it to its queue to viewers and
# the rest to that history, which fills at about 2 MiB a minute with the web avatar drawing at 30 Hz:
# about 6 minutes of flight. Measured: the server's RSS levels off about 2.5 x its limit above its
# 35 MiB at start (113 MiB with 32MiB, full after 13 min), and keeps growing without one.
DEFAULT_WEB_MEMORY_LIMIT = "16MiB"
# The web viewer's avatar draws the newest state this often, not every 200 Hz message: a browser
# shows it as smoothly, and it costs the machine (and the server's memory) a fraction.
DEFAULT_WEB_DRAW_RATE_HZ = 30.0
START_TIMEOUT_S = 30.0  # the web avatar starts Python, Zenoh and Rerun, then the server
OUTPUT_LINES_KEPT = 50
STOP_TIMEOUT_S = 3.0  # then SIGKILL: the web avatar keeps nothing, its server dies with it
POLL_S = 0.05
ANY_ADDRESS = ("0.0.0.0", "::")
ROUTE_PROBE = ("198.51.100.1", 9)  # TEST-NET-2: only picks the outgoing interface, nothing is sent
PR_SET_PDEATHSIG = 1
_RERUN_CLI = importlib.util.find_spec("rerun_cli")  # the rerun-sdk wheel's own viewer binary
RERUN_BINARY = Path(_RERUN_CLI.origin if _RERUN_CLI and _RERUN_CLI.origin else ".").parent / "rerun"
WEB_AVATAR_ROLE = "avatar-web"  # its presence on the bus, beside the avatar-host that started it
WEB_AVATAR = "web viewer's avatar"  # the children's names in the log
RERUN_SERVER = "web viewer's server (rerun)"
ANSI_ESCAPE = re.compile(r"\x1b\[[0-9;]*m")
LOG_STAMP = re.compile(r"^\d{4}-\d\d-\d\d[T ][\d:.,]+Z? +")  # the child's own time: ours is first
log = logging.getLogger("avatar_host.web_viewer")


class WebViewerError(RuntimeError):
    """A child did not start; the message holds what it printed."""


@dataclass(frozen=True, slots=True)
class WebViewerConfig:
    port: int = DEFAULT_WEB_PORT
    host: str = DEFAULT_WEB_HOST
    memory_limit: str = DEFAULT_WEB_MEMORY_LIMIT
    draw_rate_hz: float = DEFAULT_WEB_DRAW_RATE_HZ

    @property
    def data_port(self) -> int:
        return self.port + 1


def outward_address() -> str:
    """This machine's address on its default route (what another machine reaches it by)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.connect(ROUTE_PROBE)
            address: str = probe.getsockname()[0]
            return address
        except OSError:
            return socket.gethostname()


def public_address(host: str) -> str:
    """The address to put in URLs: the bound one, or the machine's real one when bound to all."""
    return outward_address() if host in ANY_ADDRESS else host


def _url_host(address: str) -> str:
    return f"[{address}]" if ":" in address else address


def data_url(address: str, config: WebViewerConfig) -> str:
    return f"rerun+http://{_url_host(address)}:{config.data_port}/proxy"


def local_address(config: WebViewerConfig) -> str:
    """Where the avatar reaches the server: loopback when it listens on every address."""
    return "127.0.0.1" if config.host in ANY_ADDRESS else config.host


def sdk_url(config: WebViewerConfig) -> str:
    return data_url(local_address(config), config)


def page_url(config: WebViewerConfig, address: str | None = None) -> str:
    """The page, told where its data is: the served viewer reads its source only from `?url=`."""
    address = address or public_address(config.host)
    return f"http://{_url_host(address)}:{config.port}/?url={quote(data_url(address, config), safe='')}"


def rerun_command(config: WebViewerConfig) -> list[str]:
    return [
        str(RERUN_BINARY),
        "--serve-web",
        *("--bind", config.host),
        *("--web-viewer-port", str(config.port)),
        *("--port", str(config.data_port)),
        *("--server-memory-limit", config.memory_limit),
        # The page fetches its data from the next port, another origin: allow pages on this port
        # under any name of this machine (by default only localhost and 127.0.0.1 are).
        *("--cors-allow-origin", f"http://*:{config.port}"),
    ]


def zenoh_flags(options: ZenohOptions) -> list[str]:
    """The avatar's Zenoh flags for the web avatar: the same network, connected rather than
    listening (its endpoints are the avatar's), a host id of its own."""
    connect = list(options.connect) or [
        re.sub(r"/(0\.0\.0\.0|\[::\]):", "/127.0.0.1:", endpoint) for endpoint in options.listen
    ]
    flags = [f"--connect={endpoint}" for endpoint in connect]
    if options.mode is not None:
        flags.append(f"--mode={options.mode}")
    if options.config_file is not None:
        flags.append(f"--zenoh-config={options.config_file}")
    if not options.multicast_scouting:
        flags.append("--no-multicast-scouting")
    return [*flags, f"--namespace={options.namespace}", f"--host-id={options.host_id}-web",
            f"--log-level={options.log_level}"]  # fmt: skip


def web_avatar_command(config: WebViewerConfig, options: ZenohOptions, avatar: AvatarConfig) -> list[str]:
    return [
        sys.executable,
        "-m",
        "avatar_host.web_avatar",
        *zenoh_flags(options),
        f"--port={config.port}",
        f"--web-host={config.host}",
        f"--web-memory-limit={config.memory_limit}",
        f"--draw-rate-hz={config.draw_rate_hz}",
        f"--stale-after-s={avatar.stale_after_s}",
        f"--trail-points={avatar.trail_points}",
    ]


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when its parent dies, even by SIGKILL."""
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def _accepts(host: str, port: int) -> bool:
    with contextlib.suppress(OSError), socket.create_connection((host, port), timeout=1.0):
        return True
    return False


class Child:
    """A child process: its output relayed into this log, its exit logged unless we stopped it."""

    def __init__(self, name: str, command: list[str], on_exit: Callable[[], None] | None = None) -> None:
        self.name = name
        self.on_exit = on_exit  # called (from its watcher thread) if it exits without being stopped
        self.output: list[str] = []
        self.stopping = False
        self.process = subprocess.Popen(
            command,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,  # Ctrl-C in the terminal reaches the parent, which stops it
            preexec_fn=_die_with_parent,
        )
        threading.Thread(target=self._relay, name=name, daemon=True).start()

    def wait_for_ports(self, host: str, ports: tuple[int, ...], timeout_s: float) -> None:
        """Until every port takes connections; WebViewerError if the child exits or time runs out."""
        deadline = time.monotonic() + timeout_s
        while not all(_accepts(host, port) for port in ports):
            if self.process.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise WebViewerError(
                    f"the {self.name} did not start on {host} ports {ports}: "
                    f"{' | '.join(self.output[-10:]) or 'no output'}"
                )
            time.sleep(POLL_S)

    def _relay(self) -> None:
        assert self.process.stdout is not None
        for raw in self.process.stdout:
            line = ANSI_ESCAPE.sub("", raw).rstrip()
            if line.strip():
                self.output = [*self.output[-OUTPUT_LINES_KEPT:], line]
                loud = any(word in line for word in (" WARN ", " WARNING ", " ERROR ", "Traceback"))
                log.log(
                    logging.WARNING if loud else logging.DEBUG, "%s: %s", self.name, LOG_STAMP.sub("", line)
                )
        code = self.process.wait()
        if not self.stopping:
            log.error(
                "the %s (pid %d) exited with code %d: the web page gets no more data; the avatar goes "
                "on, and --save keeps recording. Its last lines: %s",
                self.name,
                self.process.pid,
                code,
                " | ".join(self.output[-5:]) or "none",
            )
            if self.on_exit is not None:
                self.on_exit()

    def stop(self) -> None:
        self.stopping = True
        if self.process.poll() is not None:
            return
        self.process.terminate()
        try:
            self.process.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
