"""Start and stop the hosts, and any other program, as processes (demo, tests, benchmarks).

Each one's output goes to LOG_DIR/NAME.log; `prefix` runs it through a command that execs it, e.g.
`ip netns exec NS` (harness/netns.py).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from schemas.bus import Presence
from schemas.keys import KeySpace
from schemas.runtime import ZenohOptions, zenoh_config

BIN_DIR = Path(sys.executable).parent
# A CPU hog for the benchmarks' --load: spins until SIGINT.
HOG_CODE = "import signal, sys\nsignal.signal(signal.SIGINT, lambda *_: sys.exit(0))\nwhile True: pass"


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


def launch(name: str, argv: Sequence[str], log_dir: Path, prefix: Sequence[str] = ()) -> HostProcess:
    """Start argv (behind `prefix`) with its output in log_dir/NAME.log."""
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f"{name}.log"
    with log_path.open("wb") as log_file:
        process = subprocess.Popen(
            [*prefix, *argv],
            stdout=log_file,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
    return HostProcess(name, process, log_path)


def host_command(executable: str, *arguments: str) -> list[str]:
    """A console script of this project (in the running interpreter's bin folder) with its arguments."""
    return [str(BIN_DIR / executable), *arguments]


def module_command(module: str, *arguments: str) -> list[str]:
    return [sys.executable, "-m", module, *arguments]


def start_host(
    executable: str,
    arguments: list[str],
    log_dir: Path,
    name: str | None = None,
    prefix: Sequence[str] = (),
) -> HostProcess:
    """Start `executable` (a console script of this project) with its output in log_dir/NAME.log."""
    return launch(name or executable, host_command(executable, *arguments), log_dir, prefix)


@dataclass
class Processes:
    """Everything started, stopped in reverse order (SIGINT, then SIGKILL after a timeout)."""

    started: list[HostProcess] = field(default_factory=list)

    def add(self, process: HostProcess) -> HostProcess:
        self.started.append(process)
        return process

    def stop(self, process: HostProcess) -> int:
        code = process.stop()
        if process in self.started:
            self.started.remove(process)
        return code

    def stop_all(self) -> list[str]:
        """Stop everything still running; names of those that did not exit cleanly."""
        unclean = []
        for process in reversed(list(self.started)):
            if process.stop() not in (0, -2):  # -2: died of a SIGINT it got directly (Ctrl-C)
                unclean.append(process.name)
        self.started.clear()
        return unclean


def wait_for_file(path: Path, process: HostProcess, timeout_s: float) -> bool:
    """Wait until `path` exists, giving up early when `process` exits."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists():
            return True
        if process.process.poll() is not None:
            return False
        time.sleep(0.02)
    return path.exists()


def wait_for_hosts(port: int, roles: list[str], timeout_s: float, namespace: str = "") -> bool:
    """Connect to the sim's endpoint and wait until a host of every role holds its token."""
    options = ZenohOptions(
        connect=(f"tcp/127.0.0.1:{port}",), multicast_scouting=False, namespace=namespace, host_id="launcher"
    )
    deadline = time.monotonic() + timeout_s
    with zenoh.open(zenoh_config(options)) as session:
        presence = Presence(session, KeySpace(namespace))
        while time.monotonic() < deadline:
            presence.drain()
            if all(presence.is_online(role) for role in roles):
                return True
            time.sleep(0.02)
    return False
