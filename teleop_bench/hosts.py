"""Processes the benchmark starts: the three hosts, the probe, the floor's ping and pong, CPU hogs."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from deploy.launch import BIN_DIR, HostProcess

HOG_CODE = "import signal, sys\nsignal.signal(signal.SIGINT, lambda *_: sys.exit(0))\nwhile True: pass"


def launch(name: str, argv: list[str], log_dir: Path, prefix: list[str] | None = None) -> HostProcess:
    """Start argv (behind `prefix`, e.g. ip netns exec NS) with its output in log_dir/NAME.log."""
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f"{name}.log"
    with log_path.open("wb") as log_file:
        process = subprocess.Popen(
            [*(prefix or []), *argv],
            stdout=log_file,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
    return HostProcess(name, process, log_path)


def host_command(executable: str, *arguments: str) -> list[str]:
    return [str(BIN_DIR / executable), *arguments]


def module_command(module: str, *arguments: str) -> list[str]:
    return [sys.executable, "-m", module, *arguments]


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
