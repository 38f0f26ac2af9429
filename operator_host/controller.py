"""The controller model every input source produces: one typed state per hand, and its JSON form.

Frames: a hand's pose is in the device's tracking frame, WebXR's `local-floor` convention
(x right, y up, z towards the pilot, so forward is -z), metres; quaternions are [x, y, z, w] and
rotate controller vectors into the tracking frame. Thumbstick axes are normalised to
x right +, y forward + (WebXR reports forward as -1; sources flip it). Buttons follow the
xr-standard gamepad order: 0 trigger, 1 squeeze, 2 touchpad, 3 thumbstick, 4 a/x, 5 b/y.

The JSON form (WebSocket messages and trace lines) is

    {"t_s": 12.34, "left": HAND or null, "right": HAND or null}
    HAND = {"position_m": [x, y, z] or null, "orientation_xyzw": [x, y, z, w] or null,
            "trigger": 0..1, "grip": 0..1, "buttons": [bool, ...], "thumbstick": [x, y]}

A pose that is null or holds NaN means the hand is not tracked; anything else out of range
(a position beyond 100 m, a quaternion far from unit norm, a trigger of 5) rejects the message.
Pure: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

MAX_TRACKING_RANGE_M = 100.0
MAX_BUTTONS = 16
QUATERNION_NORM_TOLERANCE = 0.05
BUTTON_A, BUTTON_B = 4, 5  # left hand: X and Y
HAND_KEYS = {"position_m", "orientation_xyzw", "trigger", "grip", "buttons", "thumbstick"}


class InputError(ValueError):
    """Controller input that cannot be used; the message names the field."""


@dataclass(frozen=True, slots=True)
class HandState:
    """One controller: pose (None when not tracked), analog trigger and grip, buttons, thumbstick."""

    position_m: Vec3 | None = None
    orientation_xyzw: Quat | None = None
    trigger: float = 0.0
    grip: float = 0.0
    buttons: tuple[bool, ...] = ()
    thumbstick: tuple[float, float] = (0.0, 0.0)

    @property
    def tracked(self) -> bool:
        return self.position_m is not None and self.orientation_xyzw is not None

    def pressed(self, index: int) -> bool:
        return index < len(self.buttons) and self.buttons[index]


@dataclass(frozen=True, slots=True)
class ControllerState:
    """Both hands at time t_s (the source's clock, s); a hand is None when it is not connected."""

    t_s: float
    left: HandState | None = None
    right: HandState | None = None


def _number(raw: object, where: str, low: float, high: float) -> float:
    if isinstance(raw, bool) or not isinstance(raw, int | float):
        raise InputError(f"{where}: must be a number, got {type(raw).__name__}")
    value = float(raw)
    if not math.isfinite(value) or not low <= value <= high:
        raise InputError(f"{where}: must be within [{low}, {high}], got {value}")
    return value


def _pose_vector(raw: object, where: str, length: int, limit: float) -> tuple[float, ...] | None:
    """A pose vector, or None when it is null or holds NaN (tracking lost, not an error)."""
    if raw is None:
        return None
    if not isinstance(raw, list | tuple) or len(raw) != length:
        raise InputError(f"{where}: must be an array of {length} numbers or null")
    values: list[float] = []
    for index, item in enumerate(raw):
        if isinstance(item, bool) or not isinstance(item, int | float):
            raise InputError(f"{where}[{index}]: must be a number, got {type(item).__name__}")
        if math.isnan(item):
            return None
        if not -limit <= item <= limit:
            raise InputError(f"{where}[{index}]: must be within ±{limit}, got {item}")
        values.append(float(item))
    return tuple(values)


def parse_hand(raw: object, where: str) -> HandState | None:
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise InputError(f"{where}: must be an object or null")
    unknown = set(raw) - HAND_KEYS
    if unknown:
        raise InputError(f"{where}: unknown field(s) {sorted(unknown)}")
    position = _pose_vector(raw.get("position_m"), f"{where}.position_m", 3, MAX_TRACKING_RANGE_M)
    orientation = _pose_vector(raw.get("orientation_xyzw"), f"{where}.orientation_xyzw", 4, 1.0 + 1e-6)
    if orientation is not None:
        norm = math.sqrt(sum(q * q for q in orientation))
        if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
            raise InputError(f"{where}.orientation_xyzw: must have unit norm, got {norm:.3f}")
        orientation = tuple(q / norm for q in orientation)
    buttons = raw.get("buttons", [])
    if not isinstance(buttons, list | tuple) or len(buttons) > MAX_BUTTONS:
        raise InputError(f"{where}.buttons: must be an array of at most {MAX_BUTTONS} booleans")
    if not all(isinstance(b, bool) for b in buttons):
        raise InputError(f"{where}.buttons: every entry must be true or false")
    stick = raw.get("thumbstick", [0.0, 0.0])
    if not isinstance(stick, list | tuple) or len(stick) != 2:
        raise InputError(f"{where}.thumbstick: must be an array of 2 numbers")
    return HandState(
        position_m=None
        if position is None or orientation is None
        else (position[0], position[1], position[2]),
        orientation_xyzw=None
        if position is None or orientation is None
        else (orientation[0], orientation[1], orientation[2], orientation[3]),
        trigger=_number(raw.get("trigger", 0.0), f"{where}.trigger", 0.0, 1.0),
        grip=_number(raw.get("grip", 0.0), f"{where}.grip", 0.0, 1.0),
        buttons=tuple(buttons),
        thumbstick=(
            _number(stick[0], f"{where}.thumbstick[0]", -1.0, 1.0),
            _number(stick[1], f"{where}.thumbstick[1]", -1.0, 1.0),
        ),
    )


def parse_controller_state(raw: object, t_s: float | None = None) -> ControllerState:
    """Validate a decoded JSON object; t_s overrides the message's own time (e.g. arrival time)."""
    if not isinstance(raw, dict):
        raise InputError("controller state: must be a JSON object")
    if t_s is None:
        t_s = _number(raw.get("t_s"), "t_s", 0.0, 1e9)
    return ControllerState(t_s, parse_hand(raw.get("left"), "left"), parse_hand(raw.get("right"), "right"))


def hand_to_json(hand: HandState | None) -> dict[str, object] | None:
    if hand is None:
        return None
    return {
        "position_m": None if hand.position_m is None else list(hand.position_m),
        "orientation_xyzw": None if hand.orientation_xyzw is None else list(hand.orientation_xyzw),
        "trigger": hand.trigger,
        "grip": hand.grip,
        "buttons": list(hand.buttons),
        "thumbstick": list(hand.thumbstick),
    }


def state_to_json(state: ControllerState) -> dict[str, object]:
    return {"t_s": state.t_s, "left": hand_to_json(state.left), "right": hand_to_json(state.right)}
