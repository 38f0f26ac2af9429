"""Start and stop the three hosts as separate processes on loopback (demo, tests, benchmarks)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import zenoh

from schemas.bus import Presence
from schemas.cli import ZenohOptions, zenoh_config
from schemas.keys import KeySpace

BIN_DIR = Path(sys.executable).parent


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


def free_port_pair() -> int:
    """A port P with P+1 free too (avatar-host --serve-web P serves its data on P+1), on every address."""
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as first, socket.socket() as second:
            first.bind(("", 0))
            port: int = first.getsockname()[1]
            try:
                second.bind(("", port + 1))
            except (OSError, OverflowError):  # taken, or past 65535
                continue
            return port


def loopback_flags(port: int, listen: bool) -> list[str]:
    """Zenoh flags for one machine: the sim listens, the others connect, no multicast."""
    endpoint = f"tcp/127.0.0.1:{port}"
    return ["--listen" if listen else "--connect", endpoint, "--no-multicast-scouting"]


@dataclass
class HostProcess:
    name: str
    process: subprocess.Popen[bytes]
    log_path: Path

    def stop(self, timeout_s: float = 5.0) -> int:
        """SIGINT, then wait; SIGKILL if it does not exit in time (and say so in the return code)."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
        try:
            return self.process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
            return -signal.SIGKILL

    def wait_for_log(self, text: str, timeout_s: float) -> bool:
        """Wait until `text` appears in the log; False at the deadline or if the process exited."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if text in self.log_text():
                return True
            if self.process.poll() is not None:
                return text in self.log_text()
            time.sleep(0.05)
        return False

    def log_text(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""


def start_host(
    executable: str,
    arguments: list[str],
    log_dir: Path,
    name: str | None = None,
    prefix: Sequence[str] = (),
) -> HostProcess:
    """Start `executable` (a console script of this project) with its output in log_dir/NAME.log.

    `prefix` runs it through another command that then execs it, e.g. `ip netns exec NS`.
    """
    name = name or executable
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f"{name}.log"
    with log_path.open("wb") as log_file:
        process = subprocess.Popen(
            [*prefix, str(BIN_DIR / executable), *arguments],
            stdout=log_file,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
    return HostProcess(name, process, log_path)


def wait_for_hosts(port: int, roles: list[str], timeout_s: float, namespace: str = "") -> bool:
    """Connect to the sim's endpoint and wait until a host of every role holds its token."""
    options = ZenohOptions(None, (f"tcp/127.0.0.1:{port}",), (), None, False, namespace, "launcher", "INFO")
    deadline = time.monotonic() + timeout_s
    with zenoh.open(zenoh_config(options)) as session:
        presence = Presence(session, KeySpace(namespace))
        while time.monotonic() < deadline:
            presence.drain()
            if all(presence.is_online(role) for role in roles):
                return True
            time.sleep(0.02)
    return False
