"""Setpoint shaping before publishing: geofence clamp, then speed and acceleration limits. Pure.

The pilot's target may jump (a re-clutch far away, a keyboard step); what is published moves
towards it at most `max_speed_mps`, speeding up and braking at most `max_acceleration_mps2`, so
the vehicle never sees a step, and never leaves the fence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from operator_host.frames import Array, wrap_angle


@dataclass(frozen=True, slots=True)
class Limits:
    max_speed_mps: float = 1.0  # the sim refuses > 5 m/s
    max_acceleration_mps2: float = 2.0
    max_yaw_rate_rps: float = 1.0
    # Inside the sim's default fence (x, y ±50 m, z 0..30 m), with the floor above the ground.
    geofence_min_enu_m: tuple[float, float, float] = (-45.0, -45.0, 0.3)
    geofence_max_enu_m: tuple[float, float, float] = (45.0, 45.0, 25.0)

    def __post_init__(self) -> None:
        if self.max_speed_mps <= 0 or self.max_acceleration_mps2 <= 0 or self.max_yaw_rate_rps <= 0:
            raise ValueError("speed, acceleration and yaw-rate limits must be positive")
        if any(lo >= hi for lo, hi in zip(self.geofence_min_enu_m, self.geofence_max_enu_m, strict=True)):
            raise ValueError(
                f"geofence {self.geofence_min_enu_m}..{self.geofence_max_enu_m}: "
                "every min must be below its max"
            )


def clamp_to_fence(position_enu_m: Array, limits: Limits) -> Array:
    return np.clip(position_enu_m, limits.geofence_min_enu_m, limits.geofence_max_enu_m)


@dataclass(slots=True)
class ShapedSetpoint:
    """The published setpoint: position, velocity (its feed-forward) and yaw."""

    position_enu_m: Array = field(default_factory=lambda: np.zeros(3))
    velocity_enu_mps: Array = field(default_factory=lambda: np.zeros(3))
    yaw_rad: float = 0.0

    def reset(self, position_enu_m: Array, yaw_rad: float, limits: Limits) -> None:
        self.position_enu_m = clamp_to_fence(np.asarray(position_enu_m, dtype=float), limits)
        self.velocity_enu_mps = np.zeros(3)
        self.yaw_rad = wrap_angle(yaw_rad)

    def step_towards(self, target_enu_m: Array, target_yaw_rad: float, dt_s: float, limits: Limits) -> None:
        """Advance one period towards the (fenced) target within the speed and acceleration limits."""
        target = clamp_to_fence(target_enu_m, limits)
        offset = target - self.position_enu_m
        distance = float(np.linalg.norm(offset))
        # The fastest speed from which we can still stop at the target, capped by the speed limit.
        stoppable = math.sqrt(2.0 * limits.max_acceleration_mps2 * distance)
        speed = min(limits.max_speed_mps, stoppable, distance / dt_s)
        wanted = offset / distance * speed if distance > 1e-9 else np.zeros(3)
        change = wanted - self.velocity_enu_mps
        max_change = limits.max_acceleration_mps2 * dt_s
        change_norm = float(np.linalg.norm(change))
        if change_norm > max_change:
            change *= max_change / change_norm
        self.velocity_enu_mps = self.velocity_enu_mps + change
        self.position_enu_m = clamp_to_fence(self.position_enu_m + self.velocity_enu_mps * dt_s, limits)
        yaw_step = wrap_angle(target_yaw_rad - self.yaw_rad)
        max_yaw_step = limits.max_yaw_rate_rps * dt_s
        self.yaw_rad = wrap_angle(self.yaw_rad + max(-max_yaw_step, min(max_yaw_step, yaw_step)))
