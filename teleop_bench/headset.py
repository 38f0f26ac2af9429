"""The pilot's page in headless Chromium (an emulated Quest 3 with IWER, or a flat tab), driven
from Python through teleop_bench/headset.mjs: evaluate JavaScript in the page, wait for a
condition, take a screenshot. Used by the headset benchmark and the page's tests.

Needs node, Debian's chromium and the npm packages `make setup` installs (iwer, playwright-core).
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import shutil
import subprocess
import threading
from pathlib import Path
from typing import Any

DRIVER = Path(__file__).resolve().parent / "headset.mjs"
ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = Path(os.environ.get("CHROMIUM", "/usr/bin/chromium"))
CONSOLE_LINES_KEPT = 200  # the page errors kept to quote in a failure


class HeadsetError(RuntimeError):
    """The driver could not do what it was asked; the message says what the page said."""


def missing_browser_parts() -> str | None:
    """Why the page cannot be driven here, or None when it can."""
    if shutil.which("node") is None:
        return "node is not installed (make system-deps installs it as root)"
    if not CHROMIUM.exists():
        return f"{CHROMIUM} is missing (make system-deps installs Debian's chromium as root)"
    for package in ("iwer/build/iwer.min.js", "playwright-core/package.json", "three/build/three.module.js"):
        if not (ROOT / "node_modules" / package).exists():
            return f"node_modules/{package} is missing: run `make setup` (npm ci)"
    return None


class Headset:
    """One page in one browser; `xr` installs the emulated headset before the page loads."""

    def __init__(self, url: str, xr: bool = True, size: tuple[int, int] = (1280, 720)) -> None:
        args = ["node", str(DRIVER), url, "--size", f"{size[0]}x{size[1]}"] + (["--xr"] if xr else [])
        self.process = subprocess.Popen(
            args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT
        )
        self.console_errors: list[str] = []
        self._answers: queue.Queue[dict[str, Any]] = queue.Queue()
        self._next_id = 0
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        ready = self._answers.get(timeout=60.0)
        if ready.get("event") != "ready":
            raise HeadsetError(f"the driver did not start: {ready} {self._stderr()}")

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            message = json.loads(line)
            if message.get("event") == "console_error":
                self.console_errors = [*self.console_errors[-CONSOLE_LINES_KEPT:], message["text"]]
            else:
                self._answers.put(message)
        self._answers.put({"event": "exit", "ok": False, "error": "the driver exited"})

    def _stderr(self) -> str:
        if self.process.poll() is None or self.process.stderr is None:
            return ""
        return self.process.stderr.read()[-2000:]

    def _call(self, command: dict[str, Any], timeout_s: float) -> Any:
        self._next_id += 1
        command = {"id": self._next_id, **command}
        assert self.process.stdin is not None
        self.process.stdin.write(json.dumps(command) + "\n")
        self.process.stdin.flush()
        answer = self._answers.get(timeout=timeout_s)
        if not answer.get("ok"):
            raise HeadsetError(
                f"{command['op']} {command.get('js', '')[:200]!r}: {answer.get('error')} "
                f"(page errors: {self.console_errors[-5:]}) {self._stderr()}"
            )
        return answer.get("value")

    def eval(self, js: str, timeout_s: float = 60.0) -> Any:
        """The value of a JavaScript expression in the page (a promise is awaited)."""
        return self._call({"op": "eval", "js": js}, timeout_s)

    def wait(self, js: str, timeout_s: float = 30.0) -> None:
        """Until the expression is truthy in the page; HeadsetError after timeout_s."""
        self._call({"op": "wait", "js": js, "timeout_ms": int(timeout_s * 1000)}, timeout_s + 30.0)

    def screenshot(self, path: Path) -> Path:
        self._call({"op": "screenshot", "path": str(path)}, 60.0)
        return path

    def enter_vr(self) -> None:
        """Press Enter VR and wait until the page streams from the emulated headset."""
        self.wait("!document.getElementById('enter').disabled")
        self.eval("document.getElementById('enter').click()")
        self.wait("document.getElementById('xr-note').textContent.startsWith('in VR')")

    def close(self) -> None:
        if self.process.poll() is None:
            with contextlib.suppress(HeadsetError, queue.Empty):
                self._call({"op": "close"}, 30.0)
            try:
                self.process.wait(10.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()

    def __enter__(self) -> Headset:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
