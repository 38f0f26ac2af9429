"""A virtual pair of controllers for devices without 6-DoF tracking (keyboard, gamepad). Pure.

The right hand is moved by steps or velocities in the tracking frame (x right, y up, forward -z)
and its grip is always held, so the mapping's clutch is engaged and the vehicle follows it; the
left hand is tracked but never gripped: the arm follows its thumbstick, its trigger is the
gripper. Buttons are pressed for one read (a rising edge) by press_button().
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from operator_host.controller import ControllerState, HandState
from operator_host.frames import yaw_quaternion_tracking


@dataclass(slots=True)
class Pulse:
    """An axis value that lasts until `until_s` (a key press standing in for a held stick)."""

    value: float = 0.0
    until_s: float = -math.inf

    def at(self, t_s: float) -> float:
        return self.value if t_s < self.until_s else 0.0


@dataclass(slots=True)
class VirtualRig:
    position_m: list[float] = field(default_factory=lambda: [0.0, 1.2, 0.0])
    heading_rad: float = 0.0  # about the tracking frame's up axis, counter-clockwise from above
    gripper_closed: bool = False
    right_stick: tuple[Pulse, Pulse] = field(default_factory=lambda: (Pulse(), Pulse()))
    left_stick: tuple[Pulse, Pulse] = field(default_factory=lambda: (Pulse(), Pulse()))
    _pressed: dict[str, set[int]] = field(default_factory=lambda: {"left": set(), "right": set()})

    def move_forward_right_up(self, forward_m: float, right_m: float, up_m: float) -> None:
        """Move the right hand in the pilot's frame (forward is -z in the tracking frame)."""
        self.position_m[0] += right_m
        self.position_m[1] += up_m
        self.position_m[2] -= forward_m

    def turn(self, angle_rad: float) -> None:
        self.heading_rad = math.remainder(self.heading_rad + angle_rad, 2.0 * math.pi)

    def press_button(self, hand: str, index: int) -> None:
        self._pressed[hand].add(index)

    def state(self, t_s: float) -> ControllerState:
        """Both hands now; buttons pressed since the last call show as pressed in this one only."""
        right = HandState(
            position_m=(self.position_m[0], self.position_m[1], self.position_m[2]),
            orientation_xyzw=yaw_quaternion_tracking(self.heading_rad),
            grip=1.0,
            buttons=_buttons(self._pressed["right"]),
            thumbstick=(self.right_stick[0].at(t_s), self.right_stick[1].at(t_s)),
        )
        left = HandState(
            position_m=(-0.3, 1.2, 0.0),
            orientation_xyzw=(0.0, 0.0, 0.0, 1.0),
            trigger=1.0 if self.gripper_closed else 0.0,
            buttons=_buttons(self._pressed["left"]),
            thumbstick=(self.left_stick[0].at(t_s), self.left_stick[1].at(t_s)),
        )
        self._pressed = {"left": set(), "right": set()}
        return ControllerState(t_s, left, right)


def _buttons(pressed: set[int]) -> tuple[bool, ...]:
    return tuple(i in pressed for i in range(6))
