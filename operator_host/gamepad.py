"""`--input gamepad`: an SDL gamepad through pygame (`pip install -e '.[gamepad]'`), mode 2.

Mode 2 (RC convention): left stick up/down climbs and descends, left/right yaws; right stick
up/down flies forward/back, left/right flies left/right. D-pad: arm yaw and pitch; shoulder
buttons: wrist; right trigger: gripper; A take off (arms first), B land, X hold, Y resume.
Axis and button numbers are SDL's for an Xbox-style pad (GamepadLayout changes them).
The pad → rig step (apply_gamepad) is pure; GamepadSource does the pygame calls.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from typing import Any

from operator_host.controller import BUTTON_A, BUTTON_B, ControllerState
from operator_host.sources import InputSource
from operator_host.virtual import Pulse, VirtualRig

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class GamepadLayout:
    left_x: int = 0
    left_y: int = 1
    right_x: int = 3
    right_y: int = 4
    right_trigger: int = 5
    button_a: int = 0
    button_b: int = 1
    button_x: int = 2
    button_y: int = 3
    shoulder_left: int = 4
    shoulder_right: int = 5
    deadzone: float = 0.1
    speed_mps: float = 1.0  # full stick
    yaw_rate_rps: float = 0.8


@dataclass(frozen=True, slots=True)
class PadSnapshot:
    """One read of the pad: SDL axes (-1..1, y down positive), buttons, first hat (x, y up +)."""

    axes: tuple[float, ...]
    buttons: tuple[bool, ...]
    hat: tuple[int, int] = (0, 0)


def _axis(snapshot: PadSnapshot, index: int, deadzone: float) -> float:
    value = snapshot.axes[index] if index < len(snapshot.axes) else 0.0
    return 0.0 if abs(value) < deadzone else max(-1.0, min(1.0, value))


def _button(snapshot: PadSnapshot, index: int) -> bool:
    return index < len(snapshot.buttons) and snapshot.buttons[index]


def apply_gamepad(
    rig: VirtualRig,
    snapshot: PadSnapshot,
    previous: PadSnapshot | None,
    t_s: float,
    dt_s: float,
    layout: GamepadLayout,
) -> None:
    """Move the virtual controllers for one period of the pad being held as it is now."""
    dz = layout.deadzone
    forward = -_axis(snapshot, layout.right_y, dz)  # SDL: pushing up is negative
    right = _axis(snapshot, layout.right_x, dz)
    up = -_axis(snapshot, layout.left_y, dz)
    step = layout.speed_mps * dt_s
    rig.move_forward_right_up(forward * step, right * step, up * step)
    rig.turn(-_axis(snapshot, layout.left_x, dz) * layout.yaw_rate_rps * dt_s)
    held_until = t_s + 2.0 * dt_s  # the sticks below hold until the next read
    _set(rig.left_stick[0], float(snapshot.hat[0]), held_until)
    _set(rig.left_stick[1], float(snapshot.hat[1]), held_until)
    wrist = float(_button(snapshot, layout.shoulder_right)) - float(_button(snapshot, layout.shoulder_left))
    _set(rig.right_stick[1], wrist, held_until)
    trigger = snapshot.axes[layout.right_trigger] if layout.right_trigger < len(snapshot.axes) else -1.0
    rig.gripper_closed = trigger > 0.0  # SDL triggers rest at -1
    for index, (hand, button) in {
        layout.button_a: ("right", BUTTON_A),
        layout.button_b: ("right", BUTTON_B),
        layout.button_x: ("left", BUTTON_A),
        layout.button_y: ("left", BUTTON_B),
    }.items():
        if _button(snapshot, index) and not (previous is not None and _button(previous, index)):
            rig.press_button(hand, button)


def _set(pulse: Pulse, value: float, until_s: float) -> None:
    pulse.value, pulse.until_s = value, until_s


class GamepadSource(InputSource):
    name = "gamepad"
    tracks_poses = False

    def __init__(self, layout: GamepadLayout | None = None, index: int = 0) -> None:
        self.layout = layout or GamepadLayout()
        self.index = index
        self.rig = VirtualRig()
        self._pygame: Any = None
        self._joystick: Any = None
        self._previous: PadSnapshot | None = None
        self._last_s: float | None = None

    def connect(self) -> None:
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # no window needed
        try:
            import pygame
        except ImportError:
            raise RuntimeError("--input gamepad needs pygame: pip install -e '.[gamepad]'") from None
        pygame.init()
        pygame.joystick.init()
        if pygame.joystick.get_count() <= self.index:
            pygame.quit()
            raise RuntimeError(f"no gamepad #{self.index} found ({pygame.joystick.get_count()} connected)")
        self._pygame = pygame
        self._joystick = pygame.joystick.Joystick(self.index)
        log.info("gamepad: %s (mode 2: left stick climb/yaw, right stick fly)", self._joystick.get_name())

    def read(self, now_s: float) -> ControllerState | None:
        self._pygame.event.pump()
        pad = self._joystick
        snapshot = PadSnapshot(
            tuple(pad.get_axis(i) for i in range(pad.get_numaxes())),
            tuple(bool(pad.get_button(i)) for i in range(pad.get_numbuttons())),
            tuple(pad.get_hat(0)) if pad.get_numhats() else (0, 0),
        )
        dt_s = 0.0 if self._last_s is None else min(0.1, now_s - self._last_s)
        apply_gamepad(self.rig, snapshot, self._previous, now_s, dt_s, self.layout)
        self._previous, self._last_s = snapshot, now_s
        return self.rig.state(now_s)

    def close(self) -> None:
        if self._pygame is not None:
            self._pygame.quit()
            self._pygame = None
