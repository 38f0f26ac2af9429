"""The arm's joints on MAVLink, which has no message for a manipulator: one DEBUG_FLOAT_ARRAY named
"arm" (this project's convention; documented in the README). sim-host --mavlink streams it and
px4-bridge publishes it as arm/joints. Pure.

Its data: the three joint angles (rad), their rates (rad/s), the gripper's opening (m), the two
finger positions (m), and 1.0 when the gripper is commanded closed (else 0.0)."""

from __future__ import annotations

import math
from dataclasses import dataclass

NAME = "arm"
ARRAY_ID = 1
SIZE = 10


@dataclass(frozen=True, slots=True)
class ArmState:
    positions_rad: tuple[float, float, float]
    velocities_rps: tuple[float, float, float]
    gripper_opening_m: float
    finger_positions_m: tuple[float, float]
    gripper_closed: bool


def pack(state: ArmState) -> list[float]:
    """DEBUG_FLOAT_ARRAY's data (58 floats; MAVLink 2 leaves the trailing zeros off the wire)."""
    values = [*state.positions_rad, *state.velocities_rps, state.gripper_opening_m, *state.finger_positions_m]
    return [*values, 1.0 if state.gripper_closed else 0.0, *[0.0] * (58 - SIZE)]


def unpack(data: list[float]) -> ArmState | str:
    """The arm's state, or why the array is not one (too short, not finite, a bad closed flag)."""
    if len(data) < SIZE:
        return f"DEBUG_FLOAT_ARRAY '{NAME}': {len(data)} values, expected {SIZE}"
    values = [float(v) for v in data[:SIZE]]
    if not all(math.isfinite(v) for v in values):
        return f"DEBUG_FLOAT_ARRAY '{NAME}': not finite: {values}"
    if values[9] not in (0.0, 1.0):
        return f"DEBUG_FLOAT_ARRAY '{NAME}'.data[9]: {values[9]}, expected 0 (open) or 1 (closed)"
    positions, velocities = (values[0], values[1], values[2]), (values[3], values[4], values[5])
    return ArmState(positions, velocities, values[6], (values[7], values[8]), values[9] == 1.0)


def is_arm(name: str | bytes) -> bool:
    """Whether a DEBUG_FLOAT_ARRAY's name (NUL-padded, as MAVLink carries it) is this one's."""
    text = name.decode("utf-8", "replace") if isinstance(name, bytes) else name
    return text.split("\x00", 1)[0] == NAME
