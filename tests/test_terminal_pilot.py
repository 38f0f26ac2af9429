"""The terminal pilot, as a person uses it: operator-host --input keyboard in a real terminal (tmux),
driven with send-keys and read back with capture-pane, flying the real sim-host."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
import uuid
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import wait_until
from watcher import Watch

from harness.hosts import loopback_flags, start_host
from operator_host.keyboard import ARM_STEP_RAD, STEP_M
from schemas.ports import free_tcp_port

pytestmark = pytest.mark.skipif(shutil.which("tmux") is None, reason="needs tmux (make test installs it)")
OPERATOR = Path(sys.executable).parent / "operator-host"
STARTUP_S = 30.0


class Terminal:
    """A detached tmux session on a private server, 120 by 40 characters."""

    def __init__(self, command: list[str]) -> None:
        self.socket = f"aerial-avatar-{uuid.uuid4().hex[:8]}"
        shell = " ".join(command) + "; echo exit code $?; sleep 30"
        self._tmux("new-session", "-d", "-x", "120", "-y", "40", shell)

    def _tmux(self, *arguments: str) -> str:
        done = subprocess.run(
            ["tmux", "-L", self.socket, *arguments], capture_output=True, text=True, check=True
        )
        return done.stdout

    def keys(self, *keys: str) -> None:
        self._tmux("send-keys", *keys)

    def screen(self) -> str:
        return self._tmux("capture-pane", "-p")

    def wait_for(self, text: str, timeout_s: float) -> str:
        assert wait_until(lambda: text in self.screen(), timeout_s), (
            f"{text!r} not on the screen:\n{self.screen()}"
        )
        return self.screen()

    def close(self) -> None:
        subprocess.run(["tmux", "-L", self.socket, "kill-server"], capture_output=True, check=False)


def _settled_at(watch: Watch, where: Callable[[np.ndarray], bool], timeout_s: float) -> bool:
    def settled() -> bool:
        recent = [np.array(p.body.position_enu_m) for p in watch.poses[-100:]]
        return len(recent) == 100 and all(where(p) for p in recent)

    return wait_until(settled, timeout_s)


def test_the_terminal_pilot_flies_by_the_documented_steps_and_shows_what_happened(tmp_path: Path) -> None:
    port = free_tcp_port()
    sim = start_host("sim-host", loopback_flags(port, listen=True), tmp_path)
    watch = Watch.client(port)
    command = [str(OPERATOR), "--input", "keyboard", *loopback_flags(port, listen=False)]
    terminal = Terminal(command)
    try:
        assert wait_until(watch.update, STARTUP_S), sim.log_text()
        screen = terminal.wait_for("mode      disarmed", STARTUP_S)  # online, and its first status
        assert "vehicle online" in screen and "keys" in screen, screen
        terminal.keys("w")  # on the ground: not taken, and the pilot is told why
        screen = terminal.wait_for("not taken", 5.0)
        assert "t takes off" in screen, screen

        terminal.keys("t")
        terminal.wait_for("online · streaming setpoints", 20.0)
        assert _settled_at(watch, lambda p: bool(np.linalg.norm(p - watch.position) < 0.01), 20.0)
        start_m = watch.position
        terminal.keys("w", "w", "w", "d", "r")
        terminal.wait_for("last key  r: up 0.1 m", 5.0)
        goal_m = start_m + np.array([3 * STEP_M, -STEP_M, STEP_M])  # forward is east, right is south
        assert _settled_at(watch, lambda p: bool(np.linalg.norm(p - goal_m) < 0.02), 20.0), (
            watch.position,
            goal_m,
        )
        screen = terminal.screen()
        assert f"E {goal_m[0]:+6.2f}" in screen, screen  # the target the keys set, and the vehicle there

        terminal.keys("Up", "Up")  # two quick taps: two arm steps
        pitch_deg = math.degrees(2 * ARM_STEP_RAD)
        screen = terminal.wait_for(f"pitch {pitch_deg:+6.1f}°", 10.0)  # measured arm/joints reach it
        assert "last key  ↑: arm pitch +5°" in screen, screen

        terminal.keys("h")
        screen = terminal.wait_for("pilot hold", 10.0)
        terminal.keys("w")
        screen = terminal.wait_for("c resumes", 5.0)
        terminal.keys("c")
        terminal.wait_for("online · streaming setpoints", 10.0)
        terminal.keys("l")
        terminal.wait_for("mode      disarmed", 30.0)
        screen = terminal.screen()
        assert "WARNING vehicle mode: landing" not in screen and "INFO vehicle mode: landing" in screen
        # No setpoint raced the hold or the land and was refused (a loaded machine may still see a
        # command refused as stale, and that is shown as it should be).
        assert "to re-engage" not in screen, f"a refusal the pilot did not cause:\n{screen}"
        assert "clutch" not in screen, screen  # headset wording has no place here
        terminal.keys("C-c")
        screen = terminal.wait_for("exit code 0", 10.0)
        assert "vehicle mode: landing" in screen, screen  # the log, back on the terminal after the screen
    finally:
        terminal.close()
        watch.close()
        sim.stop()
