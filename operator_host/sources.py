"""Input sources behind one interface (connect / read / close), controller traces and their replay.

A trace is one JSON object per line. The first line says what it is:

    {"trace": "aerial-avatar controller trace", "version": 1, "source": "webxr"}

then one line per controller state the operator used, in order, each in the controller model's
JSON form (operator_host/controller.py) with `t_s` the seconds since the operator started
streaming: {"t_s": 0.52, "left": {...} or null, "right": {...} or null}. A line is written only
when the source gave a new state, so a pause in the input is a gap in t_s, and replaying at the
same tick times gives the mapping the same states, hence the same commands.
"""

from __future__ import annotations

import bisect
import json
import logging
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from operator_host.controller import ControllerState, InputError, parse_controller_state, state_to_json

TRACE_KIND = "aerial-avatar controller trace"
TRACE_VERSION = 1
log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class Feedback:
    """What the operator knows of the vehicle and its own state, shown by sources that can."""

    vehicle_online: bool
    mode: str
    failsafe: str
    setpoints_blocked: str
    position_enu_m: tuple[float, ...] | None
    yaw_rad: float
    streaming: bool
    clutched: bool
    gripper_closed: bool
    setpoint_enu_m: tuple[float, ...] | None = None  # the setpoint streamed now, world ENU
    setpoint_yaw_rad: float = 0.0
    latch_tracking_m: tuple[float, ...] | None = None  # where the clutch engaged, tracking frame
    tracking: dict[str, str] | None = None  # per hand: ok, no input, stale, not tracked, frozen
    clutch_note: str = ""  # why the clutch let go by itself (tracking lost), '' otherwise
    arm_joints_rad: tuple[float, ...] | None = None  # measured [arm_yaw, arm_pitch, wrist] (arm/joints)
    arm_target_rad: tuple[float, ...] | None = None  # what cmd/arm asks for now
    refusal: str = ""  # the vehicle's newest refusal since this operator started, '' if none
    refusals: int = 0  # refusals seen since this operator started


class InputSource(ABC):
    """A pilot input device. read() is called once per streaming period and must not block."""

    name = "input"
    tracks_poses = True  # poses come from a tracker (a frozen one means tracking is lost)
    draws_state = False  # shows the robot and its world (the headset page): give it show_state()

    @abstractmethod
    def connect(self) -> None:
        """Open the device (start the server, open the joystick, ...); raise with a clear reason."""

    @abstractmethod
    def read(self, now_s: float) -> ControllerState | None:
        """The newest controller state (its t_s on the operator's clock), None before the first."""

    @abstractmethod
    def close(self) -> None: ...

    def feedback(self, feedback: Feedback) -> None:  # noqa: B027 - optional for sources, by design
        """Show the pilot the vehicle's state (sources without a display ignore it)."""

    def show_state(self, key: str, payload: bytes | str) -> None:  # noqa: B027 - optional, by design
        """A validated state, model or world message (its msgpack payload) for sources that draw;
        called from the relay's thread."""

    def finished(self, now_s: float) -> bool:
        """True when the source has nothing more to give (the end of a replay)."""
        return False


class TraceError(ValueError):
    """A trace file that cannot be replayed; the message names the line."""


class TraceRecorder:
    """Writes the states an operator used to a trace file, one JSON object per line."""

    def __init__(self, path: Path, source_name: str) -> None:
        self.path = path
        self._file: TextIO = path.open("w", encoding="utf-8")
        self._last_t_s: float | None = None
        self._write({"trace": TRACE_KIND, "version": TRACE_VERSION, "source": source_name})

    def _write(self, obj: dict[str, object]) -> None:
        self._file.write(json.dumps(obj, allow_nan=False, separators=(",", ":")) + "\n")

    def record(self, state: ControllerState | None) -> None:
        if state is None or state.t_s == self._last_t_s:
            return
        self._last_t_s = state.t_s
        self._write(state_to_json(state))

    def close(self) -> None:
        self._file.close()


def load_trace(path: Path) -> list[ControllerState]:
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as error:
        raise TraceError(f"cannot read trace {path}: {error.strerror}") from None
    if not lines:
        raise TraceError(f"{path}: empty, expected a '{TRACE_KIND}' header line")
    try:
        header = json.loads(lines[0])
    except json.JSONDecodeError as error:
        raise TraceError(f"{path}:1: not JSON: {error.msg}") from None
    if not isinstance(header, dict) or header.get("trace") != TRACE_KIND:
        raise TraceError(f'{path}:1: not a controller trace (expected "trace": "{TRACE_KIND}")')
    if header.get("version") != TRACE_VERSION:
        raise TraceError(f"{path}:1: trace version {header.get('version')} is not {TRACE_VERSION}")
    states: list[ControllerState] = []
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        try:
            state = parse_controller_state(json.loads(line))
        except json.JSONDecodeError as error:
            raise TraceError(f"{path}:{number}: not JSON: {error.msg}") from None
        except InputError as error:
            raise TraceError(f"{path}:{number}: {error}") from None
        if states and state.t_s < states[-1].t_s:
            raise TraceError(f"{path}:{number}: t_s {state.t_s} is earlier than the line before")
        states.append(state)
    if not states:
        raise TraceError(f"{path}: no controller states after the header")
    return states


class ReplaySource(InputSource):
    """Gives, at each tick, the newest traced state whose t_s is not after the tick's time."""

    name = "replay"

    def __init__(self, states: list[ControllerState], tail_s: float = 1.0) -> None:
        self.states = states
        self._times = [s.t_s for s in states]
        self.end_s = states[-1].t_s + tail_s

    def connect(self) -> None:
        log.info("replaying %d controller states over %.1f s", len(self.states), self.states[-1].t_s)

    def read(self, now_s: float) -> ControllerState | None:
        index = bisect.bisect_right(self._times, now_s) - 1
        return self.states[index] if index >= 0 else None

    def close(self) -> None:
        pass

    def finished(self, now_s: float) -> bool:
        return now_s >= self.end_s
