"""The terminal pilot's screen: the vehicle, its target, the arm, the link, what the last key did,
the refusals, and the log below, redrawn in place (rich's live display on the alternate screen).

`render` is pure (a view in, lines out); PilotScreen is the terminal I/O. While the screen is
open and the log would go to the same terminal, log records are shown in its log pane instead (and
printed again when it closes, so they stay on the terminal); with the log redirected
(`2> pilot.log`) they go there as usual. The operator loop's timing warnings are counted on the
screen rather than scrolled through the log pane.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from collections import deque
from dataclasses import dataclass, field

from rich.console import Console
from rich.live import Live
from rich.text import Text

from operator_host.sources import Feedback

TIMING_LOGGER = "operator_host.timing"  # the loop's lateness warnings: counted, not scrolled
LOG_PANE_LINES = 8
REFRESH_PERIOD_S = 0.1
KEPT_LOG_LINES = 1000  # printed back on the terminal when the screen closes


@dataclass(slots=True)
class PilotView:
    """Everything the screen shows."""

    keys_help: str
    feedback: Feedback | None = None
    last_key: str = ""
    late_ticks: int = 0  # times the operator loop fell behind its schedule
    worst_late_ms: float = 0.0
    log_lines: deque[str] = field(default_factory=lambda: deque(maxlen=LOG_PANE_LINES))


def _xyz(position_m: tuple[float, ...] | None) -> str:
    if position_m is None:
        return "E   —    N   —    U   —  "
    east, north, up = position_m
    return f"E {east:+6.2f}  N {north:+6.2f}  U {up:5.2f} m"


def _degrees(angle_rad: float) -> str:
    return f"{math.degrees(angle_rad):+5.0f}°"


def _arm(angles_rad: tuple[float, ...] | None) -> str:
    if angles_rad is None:
        return "—"
    yaw, pitch, wrist = (math.degrees(a) for a in angles_rad)
    return f"yaw {yaw:+6.1f}°  pitch {pitch:+6.1f}°  wrist {wrist:+6.1f}°"


def render(view: PilotView) -> list[str]:
    """The screen's lines."""
    fb = view.feedback
    lines = ["aerial-avatar · terminal pilot"]
    if fb is None:
        lines.append("link      waiting for the operator loop")
    else:
        link = "vehicle online" if fb.vehicle_online else "NO VEHICLE: nothing is sent"
        stream = "streaming setpoints" if fb.streaming else "setpoints paused"
        blocked = f" ({fb.setpoints_blocked})" if fb.setpoints_blocked else ""
        lines += [
            f"link      {link} · {stream}{blocked}",
            f"mode      {fb.mode or '—'}   failsafe {fb.failsafe or '—'}",
            f"vehicle   {_xyz(fb.position_enu_m)}   heading {_degrees(fb.yaw_rad)}",
            f"target    {_xyz(fb.setpoint_enu_m)}   heading {_degrees(fb.setpoint_yaw_rad)}"
            if fb.setpoint_enu_m is not None
            else "target    — (no setpoint: the vehicle flies on its own target)",
            f"arm       {_arm(fb.arm_joints_rad)}   gripper {'closed' if fb.gripper_closed else 'open'}",
            f"arm target {_arm(fb.arm_target_rad)}",
            f"refused   {fb.refusal or '—'}" + (f"   ({fb.refusals} this session)" if fb.refusals else ""),
        ]
    lines.append(f"last key  {view.last_key or '—'}")
    if view.late_ticks:
        times = f"{view.late_ticks} time{'s' if view.late_ticks != 1 else ''}"
        lines.append(f"operator  loop fell behind {times} (worst {view.worst_late_ms:.0f} ms)")
    lines.append("── log " + "─" * 40)
    lines += list(view.log_lines)
    lines.append("── keys " + "─" * 39)
    lines.append(view.keys_help)
    return lines


class _PaneHandler(logging.Handler):
    def __init__(self, screen: PilotScreen) -> None:
        super().__init__()
        self.screen = screen
        self.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s", "%H:%M:%S"))
        self.kept: deque[str] = deque(maxlen=KEPT_LOG_LINES)

    def emit(self, record: logging.LogRecord) -> None:
        if record.name == TIMING_LOGGER:
            self.screen.late(record)
            return
        line = self.format(record)
        self.kept.append(line)
        self.screen.log_line(line)


class PilotScreen:
    """The live screen on this terminal (stdout); a no-op until open()."""

    def __init__(self, keys_help: str) -> None:
        self.view = PilotView(keys_help)
        self._live: Live | None = None
        self._pane: _PaneHandler | None = None
        self._moved: list[logging.Handler] = []
        self._next_refresh_s = 0.0

    def open(self) -> None:
        console = Console(file=sys.stdout)
        self._live = Live(Text(""), console=console, screen=True, auto_refresh=False)
        self._live.start()
        root = logging.getLogger()
        self._pane = _PaneHandler(self)
        if sys.stderr.isatty():  # the log would scribble over the screen: show it in the pane
            self._moved = [h for h in root.handlers if isinstance(h, logging.StreamHandler)]
            for handler in self._moved:
                root.removeHandler(handler)
        else:  # it goes to a file: only the timing warnings are taken off it, and counted here
            self._pane.addFilter(lambda record: record.name == TIMING_LOGGER)
        root.addHandler(self._pane)
        self._draw(force=True)

    def show(self, feedback: Feedback) -> None:
        self.view.feedback = feedback
        self._draw()

    def key(self, text: str) -> None:
        self.view.last_key = text
        self._draw(force=True)

    def log_line(self, line: str) -> None:
        self.view.log_lines.append(line)

    def late(self, record: logging.LogRecord) -> None:
        self.view.late_ticks += 1
        late_ms = record.args[0] if isinstance(record.args, tuple) and record.args else 0.0
        if isinstance(late_ms, int | float):
            self.view.worst_late_ms = max(self.view.worst_late_ms, float(late_ms))

    def _draw(self, force: bool = False) -> None:
        now_s = time.monotonic()
        if self._live is None or (not force and now_s < self._next_refresh_s):
            return
        self._next_refresh_s = now_s + REFRESH_PERIOD_S
        self._live.update(Text("\n".join(render(self.view))), refresh=True)

    def close(self) -> None:
        if self._live is None:
            return
        self._live.stop()
        self._live = None
        root = logging.getLogger()
        if self._pane is not None:
            root.removeHandler(self._pane)
        for handler in self._moved:
            root.addHandler(handler)
        if self._moved and self._pane is not None:  # the session's log, back on the terminal
            sys.stderr.write("".join(line + "\n" for line in self._pane.kept))
