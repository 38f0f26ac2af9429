"""`--input keyboard`: fly from a terminal. Each key press is one step; the keys are in KEYS.

The key → rig logic (KeyboardRig) is pure: a move key moves the virtual right hand by STEP_M (the
vehicle follows it one to one), q/e turn it by TURN_RAD, and an arm key queues exactly ARM_STEP_RAD
on its joint, delivered through the virtual stick over the next ticks, so quick taps add up and
one press is always one step. KeyboardSource reads the terminal in cbreak mode (Ctrl-C still stops
the operator) without blocking, draws the pilot's screen (operator_host/pilot_screen.py) and
restores the terminal on close. Moves are only taken while setpoints stream; otherwise the screen
says why the key was not taken.
"""

from __future__ import annotations

import logging
import math
import os
import select
import sys
import termios
import tty
from dataclasses import dataclass
from typing import Any

from operator_host.controller import BUTTON_A, BUTTON_B, ControllerState
from operator_host.mapping import MappingConfig
from operator_host.pilot_screen import PilotScreen
from operator_host.sources import Feedback, InputSource
from operator_host.virtual import Pulse, VirtualRig

STEP_M = 0.1
TURN_RAD = math.radians(10.0)
ARM_STEP_RAD = math.radians(5.0)
_MOVES = {  # key: (forward, right, up) in steps, and what it does
    "w": ((1, 0, 0), "forward"),
    "s": ((-1, 0, 0), "back"),
    "d": ((0, 1, 0), "right"),
    "a": ((0, -1, 0), "left"),
    "r": ((0, 0, 1), "up"),
    "f": ((0, 0, -1), "down"),
}
# key: (joint, sign); joints: 0 arm yaw, 1 arm pitch, 2 wrist (the mapping's arm targets)
_ARM_KEYS = {"left": (0, 1), "right": (0, -1), "up": (1, 1), "down": (1, -1), "]": (2, 1), "[": (2, -1)}
_JOINT_NAMES = ("arm yaw", "arm pitch", "wrist")
_BUTTONS = {  # key: (hand, button, what it asks for)
    "t": ("right", BUTTON_A, "arm + take off"),
    "l": ("right", BUTTON_B, "land"),
    "h": ("left", BUTTON_A, "hold"),
    "c": ("left", BUTTON_B, "resume"),
}
KEYS = (
    f"w/s a/d r/f: forward/back, left/right, up/down ({STEP_M:g} m a press); "
    f"q/e: yaw left/right ({math.degrees(TURN_RAD):g}°); arrows: arm yaw and pitch, [ ]: wrist "
    f"({math.degrees(ARM_STEP_RAD):g}°); g: gripper; t: arm + take off, l: land, h: hold, "
    "c: resume; Ctrl-C quits"
)
_ARROWS = {"\x1b[A": "up", "\x1b[B": "down", "\x1b[C": "right", "\x1b[D": "left"}
log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class KeyResult:
    """What a key did (`taken`), or which key was not taken because setpoints do not stream."""

    text: str
    taken: bool = True


@dataclass(slots=True)
class StepQueue:
    """An angle still to be delivered through a stick axis: at most `per_tick_rad` a tick, as the
    axis value the mapping turns into exactly that much (it applies a deadzone, then the rate)."""

    per_tick_rad: float
    deadzone: float
    pending_rad: float = 0.0

    def add(self, angle_rad: float) -> None:
        self.pending_rad += angle_rad

    def next_axis_value(self) -> float:
        """The axis value for this tick (0 when nothing is pending); the pending angle shrinks."""
        if self.pending_rad == 0.0:
            return 0.0
        delivered = max(-self.per_tick_rad, min(self.per_tick_rad, self.pending_rad))
        self.pending_rad -= delivered
        share = abs(delivered) / self.per_tick_rad  # of full stick, after the deadzone
        return math.copysign(self.deadzone + share * (1.0 - self.deadzone), delivered)


class KeyboardRig:
    """Turns key presses into a virtual controller pair; one state() call per mapping tick."""

    def __init__(self, mapping: MappingConfig | None = None, period_s: float = 0.02) -> None:
        mapping = mapping or MappingConfig()
        self.rig = VirtualRig()
        arm_tick_rad = mapping.stick_arm_rate_rps * period_s
        wrist_tick_rad = mapping.stick_wrist_rate_rps * period_s
        self.arm_steps = (
            StepQueue(arm_tick_rad, mapping.stick_deadzone),
            StepQueue(arm_tick_rad, mapping.stick_deadzone),
            StepQueue(wrist_tick_rad, mapping.stick_deadzone),
        )
        self._arm_sticks: tuple[Pulse, Pulse, Pulse] = (
            self.rig.left_stick[0],
            self.rig.left_stick[1],
            self.rig.right_stick[1],
        )
        self._stick_signs = (-1.0, 1.0, 1.0)  # stick right turns the arm clockwise (yaw down)

    def press(self, key: str, streaming: bool = True) -> KeyResult | None:
        """Apply one key; what it did, for the pilot (None: the key means nothing). While setpoints
        do not stream, moves and turns are not taken (the vehicle would not follow them)."""
        rig = self.rig
        if key in _MOVES or key in ("q", "e"):
            if not streaming:
                return KeyResult(key, taken=False)
            if key in _MOVES:
                (forward, right, up), what = _MOVES[key]
                rig.move_forward_right_up(forward * STEP_M, right * STEP_M, up * STEP_M)
                return KeyResult(f"{key}: {what} {STEP_M:g} m")
            rig.turn(TURN_RAD if key == "q" else -TURN_RAD)
            return KeyResult(f"{key}: yaw {'left' if key == 'q' else 'right'} {math.degrees(TURN_RAD):g}°")
        if key in _ARM_KEYS:
            joint, sign = _ARM_KEYS[key]
            self.arm_steps[joint].add(sign * ARM_STEP_RAD)
            step_deg = sign * math.degrees(ARM_STEP_RAD)
            return KeyResult(f"{_key_name(key)}: {_JOINT_NAMES[joint]} {step_deg:+g}°")
        if key == "g":
            rig.gripper_closed = not rig.gripper_closed
            return KeyResult("g: gripper " + ("closing" if rig.gripper_closed else "opening"))
        if key in _BUTTONS:
            hand, button, what = _BUTTONS[key]
            rig.press_button(hand, button)
            return KeyResult(f"{key}: {what} requested")
        return None

    def state(self, t_s: float) -> ControllerState:
        for queue, stick, sign in zip(self.arm_steps, self._arm_sticks, self._stick_signs, strict=True):
            stick.value, stick.until_s = sign * queue.next_axis_value(), math.inf
        return self.rig.state(t_s)


def _key_name(key: str) -> str:
    return {"up": "↑", "down": "↓", "left": "←", "right": "→"}.get(key, key)


def split_keys(text: str) -> list[str]:
    """Characters and arrow-key escape sequences, in order."""
    keys: list[str] = []
    index = 0
    while index < len(text):
        sequence = text[index : index + 3]
        if sequence in _ARROWS:
            keys.append(_ARROWS[sequence])
            index += 3
        else:
            keys.append(text[index])
            index += 1
    return keys


def not_taken_reason(feedback: Feedback | None) -> str:
    """Why a move key is not taken now (setpoints do not stream), in the pilot's words."""
    if feedback is None or not feedback.vehicle_online:
        return "no vehicle online"
    if feedback.setpoints_blocked:
        return f"vehicle {feedback.mode}, {feedback.setpoints_blocked}: c resumes"
    if feedback.mode in ("disarmed", "armed"):
        return f"vehicle {feedback.mode}: t takes off"
    return f"vehicle {feedback.mode or 'not reporting'}: not flying on setpoints"


class KeyboardSource(InputSource):
    name = "keyboard"
    tracks_poses = False

    def __init__(self, mapping: MappingConfig | None = None, period_s: float = 0.02) -> None:
        self.keys = KeyboardRig(mapping, period_s)
        self.screen = PilotScreen(KEYS)
        self._saved: list[Any] | None = None
        self._fd = -1
        self._feedback: Feedback | None = None

    def connect(self) -> None:
        if not sys.stdin.isatty():
            raise RuntimeError("--input keyboard needs a terminal on standard input")
        self._fd = sys.stdin.fileno()
        self._saved = termios.tcgetattr(self._fd)
        tty.setcbreak(self._fd)
        self.screen.open()
        log.info("%s", KEYS)

    def read(self, now_s: float) -> ControllerState | None:
        while select.select([self._fd], [], [], 0.0)[0]:
            text = os.read(self._fd, 64).decode(errors="replace")
            if not text:
                break
            for key in split_keys(text):
                self._press(key)
        return self.keys.state(now_s)

    def _press(self, key: str) -> None:
        feedback = self._feedback
        streaming = feedback is not None and feedback.streaming
        did = self.keys.press(key, streaming)
        if did is None:
            self.screen.key(f"{_key_name(key)!r} does nothing (keys below)")
        elif not did.taken:
            self.screen.key(f"{did.text}: not taken, {not_taken_reason(feedback)}")
        else:
            self.screen.key(did.text)

    def feedback(self, feedback: Feedback) -> None:
        self._feedback = feedback
        self.screen.show(feedback)

    def close(self) -> None:
        self.screen.close()
        if self._saved is not None:
            termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
            self._saved = None
