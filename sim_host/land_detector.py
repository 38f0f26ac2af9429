"""Touchdown as an autopilot detects it (PX4's multicopter land detector), wherever the vehicle is.

The vehicle has landed when, for `trigger_s` without a break, it is not climbing or descending, not
sliding, not rotating, and the thrust the controller asks for is well below the hover thrust:
something other than the rotors is carrying it. No height is involved, so a landing on the ground,
a table or a roof is detected the same way. PX4's LNDMC_Z_VEL_MAX, LNDMC_XY_VEL_MAX, LNDMC_ROT_MAX
and LNDMC_LOW_T_THR are the same conditions. Pure: the caller keeps the seconds held and feeds
them back each tick.
"""

from __future__ import annotations

from dataclasses import dataclass

_ROUNDING_S = 1e-9  # a sum of ticks that should reach the trigger time may fall short by this much


@dataclass(frozen=True, slots=True)
class LandDetectorConfig:
    max_vertical_speed_mps: float = 0.1
    max_horizontal_speed_mps: float = 0.5
    max_rotation_rad_s: float = 0.35  # 20 deg/s, PX4's LNDMC_ROT_MAX
    low_thrust_fraction: float = 0.3  # of the hover thrust, PX4's LNDMC_LOW_T_THR
    trigger_s: float = 0.3


@dataclass(slots=True)  # not frozen: one is made every tick, and a frozen one costs 4x as much to make
class Motion:
    """What the detector reads each tick."""

    vertical_speed_mps: float
    horizontal_speed_mps: float
    rotation_rad_s: float
    thrust_command_n: float  # collective thrust the controller asks for; 0 with the motors off
    hover_thrust_n: float


def resting(motion: Motion, config: LandDetectorConfig) -> bool:
    """Whether this tick looks like a vehicle carried by what it stands on."""
    return (
        abs(motion.vertical_speed_mps) < config.max_vertical_speed_mps
        and motion.horizontal_speed_mps < config.max_horizontal_speed_mps
        and motion.rotation_rad_s < config.max_rotation_rad_s
        and motion.thrust_command_n < config.low_thrust_fraction * motion.hover_thrust_n
    )


def held_s(previous_s: float, motion: Motion, dt_s: float, config: LandDetectorConfig) -> float:
    """How long the vehicle has been resting without a break, after this tick."""
    return previous_s + dt_s if resting(motion, config) else 0.0


def landed(held_for_s: float, config: LandDetectorConfig) -> bool:
    return held_for_s >= config.trigger_s - _ROUNDING_S
