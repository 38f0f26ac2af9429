"""`--input keyboard`: fly from a terminal. Each key press is a step; the keys are in KEYS_HELP.

The key → rig logic (KeyboardRig) is pure; KeyboardSource reads the terminal in cbreak mode
(Ctrl-C still stops the operator) without blocking and restores the terminal on close.
"""

from __future__ import annotations

import logging
import math
import os
import select
import sys
import termios
import tty
from typing import Any

from operator_host.controller import BUTTON_A, BUTTON_B, ControllerState
from operator_host.sources import InputSource
from operator_host.virtual import Pulse, VirtualRig

STEP_M = 0.1
TURN_RAD = math.radians(10.0)
PULSE_S = 0.15  # an arm key holds its stick for this long: 0.12 rad at the default 0.8 rad/s
KEYS_HELP = (
    "keys: w/s forward/back, a/d left/right, r/f up/down, q/e yaw left/right (0.1 m, 10° a press); "
    "arrows: arm yaw and pitch, [ ]: wrist; g: gripper; t: arm + take off, l: land, h: hold, "
    "c: resume (continue); Ctrl-C quits"
)
_ARROWS = {"\x1b[A": "up", "\x1b[B": "down", "\x1b[C": "right", "\x1b[D": "left"}
log = logging.getLogger(__name__)


class KeyboardRig:
    """Turns key presses into a virtual controller pair."""

    def __init__(self) -> None:
        self.rig = VirtualRig()

    def press(self, key: str, t_s: float) -> bool:
        """Apply one key; False if it means nothing."""
        rig = self.rig
        moves = {
            "w": (STEP_M, 0.0, 0.0),
            "s": (-STEP_M, 0.0, 0.0),
            "d": (0.0, STEP_M, 0.0),
            "a": (0.0, -STEP_M, 0.0),
            "r": (0.0, 0.0, STEP_M),
            "f": (0.0, 0.0, -STEP_M),
        }
        pulses = {
            "left": (rig.left_stick[0], -1.0),
            "right": (rig.left_stick[0], 1.0),
            "up": (rig.left_stick[1], 1.0),
            "down": (rig.left_stick[1], -1.0),
            "[": (rig.right_stick[1], -1.0),
            "]": (rig.right_stick[1], 1.0),
        }
        buttons = {
            "t": ("right", BUTTON_A),
            "l": ("right", BUTTON_B),
            "h": ("left", BUTTON_A),
            "c": ("left", BUTTON_B),
        }
        if key in moves:
            rig.move_forward_right_up(*moves[key])
        elif key in ("q", "e"):
            rig.turn(TURN_RAD if key == "q" else -TURN_RAD)
        elif key in pulses:
            pulse, value = pulses[key]
            _hold(pulse, value, t_s + PULSE_S)
        elif key == "g":
            rig.gripper_closed = not rig.gripper_closed
        elif key in buttons:
            rig.press_button(*buttons[key])
        else:
            return False
        return True


def _hold(pulse: Pulse, value: float, until_s: float) -> None:
    pulse.value, pulse.until_s = value, until_s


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


class KeyboardSource(InputSource):
    name = "keyboard"
    tracks_poses = False

    def __init__(self) -> None:
        self.keys = KeyboardRig()
        self._saved: list[Any] | None = None
        self._fd = -1

    def connect(self) -> None:
        if not sys.stdin.isatty():
            raise RuntimeError("--input keyboard needs a terminal on standard input")
        self._fd = sys.stdin.fileno()
        self._saved = termios.tcgetattr(self._fd)
        tty.setcbreak(self._fd)
        log.info("%s", KEYS_HELP)

    def read(self, now_s: float) -> ControllerState | None:
        while select.select([self._fd], [], [], 0.0)[0]:
            text = os.read(self._fd, 64).decode(errors="replace")
            if not text:
                break
            for key in split_keys(text):
                if not self.keys.press(key, now_s):
                    log.info("key %r does nothing; %s", key, KEYS_HELP)
        return self.keys.rig.state(now_s)

    def close(self) -> None:
        if self._saved is not None:
            termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
            self._saved = None
