"""Setpoint shaping before publishing: geofence clamp, then speed and acceleration limits. Pure.

Every source of setpoints goes through it: the pilot's inputs (through the Mapper) and missions.

The pilot's target may jump (a re-clutch far away, a keyboard step); what is published moves
towards it at most `max_speed_mps`, speeding up and braking at most `max_acceleration_mps2`, so
the vehicle never sees a step, and never leaves the fence. A target that moves (a hand) is
followed at its own pace, holding back only as far as a hand that stops hard needs (see
`ShapedSetpoint`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from operator_host.frames import Array, wrap_angle
from schemas import Setpoint
from schemas.vehicle_limits import GEOFENCE_MAX_ENU_M, GEOFENCE_MIN_ENU_M, Triple

# The operator's fence sits inside the vehicle's (schemas/vehicle_limits.py) by this much, m: 5 m in
# from its sides and its ceiling, and its floor 0.3 m above the ground.
FENCE_INSET_FROM_MIN_M: Triple = (5.0, 5.0, 0.3)
FENCE_INSET_FROM_MAX_M: Triple = (5.0, 5.0, 5.0)


def _moved(corner_m: Triple, by_m: Triple, sign: float) -> Triple:
    return (corner_m[0] + sign * by_m[0], corner_m[1] + sign * by_m[1], corner_m[2] + sign * by_m[2])


FENCE_MIN_ENU_M = _moved(GEOFENCE_MIN_ENU_M, FENCE_INSET_FROM_MIN_M, +1.0)
FENCE_MAX_ENU_M = _moved(GEOFENCE_MAX_ENU_M, FENCE_INSET_FROM_MAX_M, -1.0)


@dataclass(frozen=True, slots=True)
class Limits:
    max_speed_mps: float = 1.0  # the vehicle refuses setpoints above schemas.vehicle_limits.MAX_SPEED_MPS
    max_acceleration_mps2: float = 2.0
    max_yaw_rate_rps: float = 1.0
    geofence_min_enu_m: Triple = FENCE_MIN_ENU_M
    geofence_max_enu_m: Triple = FENCE_MAX_ENU_M
    # A moving target that stops this many times as hard as max_acceleration_mps2 (or softer) is
    # not overshot. At speed v the setpoint then trails it by v/2a (1 - 1/factor) s, and one that
    # stops dead is overshot by v²/(2a factor): 1 is no lag; the larger, the closer to v/2a of lag
    # and no overshoot. 2: 39 ms behind a hand on a 0.4 m circle in 8 s, 12 mm past a dead stop.
    target_braking_factor: float = 2.0
    # The setpoint's velocity is sent as feed-forward while the target moves (a hand). Once the
    # target stands still (a keyboard step, a released clutch) it fades out over this long, and
    # the vehicle arrives on its own damping: a 0.1 m step fed forward overshoots 31 %, without 0.4 %.
    feed_forward_fade_s: float = 0.5

    def __post_init__(self) -> None:
        if self.max_speed_mps <= 0 or self.max_acceleration_mps2 <= 0 or self.max_yaw_rate_rps <= 0:
            raise ValueError("speed, acceleration and yaw-rate limits must be positive")
        if any(lo >= hi for lo, hi in zip(self.geofence_min_enu_m, self.geofence_max_enu_m, strict=True)):
            raise ValueError(
                f"geofence {self.geofence_min_enu_m}..{self.geofence_max_enu_m}: "
                "every min must be below its max"
            )
        if not self.target_braking_factor >= 1.0:
            raise ValueError(f"target_braking_factor {self.target_braking_factor} must be at least 1")
        if not self.feed_forward_fade_s > 0.0:
            raise ValueError(f"feed_forward_fade_s {self.feed_forward_fade_s} must be positive")


def clamp_to_fence(position_enu_m: Array, limits: Limits) -> Array:
    return np.clip(position_enu_m, limits.geofence_min_enu_m, limits.geofence_max_enu_m)


@dataclass(slots=True)
class ShapedSetpoint:
    """The published setpoint: position, velocity (its feed-forward) and yaw.

    The target's velocity (its change over the last period) is fed forward and only the gap left
    over is closed, so a steadily moving target is tracked without the lag of chasing it. The
    speed is capped so that braking at the limit from the next period on stops the setpoint where
    the target would stop if it braked `target_braking_factor` times as hard: a still target (a
    jump, a released clutch) is reached without overshoot, as before, and a moving one is
    trailed only by the difference of those braking distances. What is published as the
    velocity (`feed_forward_mps`) is that velocity while the target moves, fading to none while it
    stands still.
    """

    position_enu_m: Array = field(default_factory=lambda: np.zeros(3))
    velocity_enu_mps: Array = field(default_factory=lambda: np.zeros(3))
    yaw_rad: float = 0.0
    previous_target_enu_m: Array | None = None  # the fenced target of the last step
    feed_forward_share: float = 0.0  # 1 while the target moves, fading to 0 while it is still

    @property
    def feed_forward_mps(self) -> Array:
        """The velocity to publish with the position (the sim's velocity feed-forward)."""
        return self.velocity_enu_mps * self.feed_forward_share

    def as_setpoint(self) -> Setpoint:
        """What is published: the shaped position, its feed-forward and yaw."""
        return Setpoint(
            tuple(float(v) for v in self.position_enu_m),
            tuple(float(v) for v in self.feed_forward_mps),
            float(self.yaw_rad),
        )

    def reset(self, position_enu_m: Array, yaw_rad: float, limits: Limits) -> None:
        self.position_enu_m = clamp_to_fence(np.asarray(position_enu_m, dtype=float), limits)
        self.velocity_enu_mps = np.zeros(3)
        self.yaw_rad = wrap_angle(yaw_rad)
        self.previous_target_enu_m = None
        self.feed_forward_share = 0.0

    def step_towards(self, target_enu_m: Array, target_yaw_rad: float, dt_s: float, limits: Limits) -> None:
        """Advance one period towards the (fenced) target within the speed and acceleration limits."""
        target = clamp_to_fence(np.asarray(target_enu_m, dtype=float), limits)
        target_velocity = self._target_velocity_mps(target, dt_s, limits)
        self.previous_target_enu_m = target
        moving = bool(target_velocity.any())
        fade = dt_s / limits.feed_forward_fade_s
        self.feed_forward_share = 1.0 if moving else max(0.0, self.feed_forward_share - fade)
        # Keep the target's pace, and close what is left as if it kept it too ...
        gap = target - target_velocity * dt_s - self.position_enu_m
        wanted = target_velocity + _closing_mps(gap, dt_s, limits)
        # ... never faster than lets us stop where the target would, braking harder than we may.
        target_braking_mps2 = limits.max_acceleration_mps2 * limits.target_braking_factor
        target_stop = target + target_velocity * _norm(target_velocity) / (2.0 * target_braking_mps2)
        stoppable = _stoppable_mps(
            _norm(target_stop - self.position_enu_m), limits.max_acceleration_mps2, dt_s
        )
        wanted = _capped(wanted, min(limits.max_speed_mps, stoppable))
        change = _capped(wanted - self.velocity_enu_mps, limits.max_acceleration_mps2 * dt_s)
        self.velocity_enu_mps = self.velocity_enu_mps + change
        self.position_enu_m = clamp_to_fence(self.position_enu_m + self.velocity_enu_mps * dt_s, limits)
        yaw_step = wrap_angle(target_yaw_rad - self.yaw_rad)
        max_yaw_step = limits.max_yaw_rate_rps * dt_s
        self.yaw_rad = wrap_angle(self.yaw_rad + max(-max_yaw_step, min(max_yaw_step, yaw_step)))

    def _target_velocity_mps(self, target_enu_m: Array, dt_s: float, limits: Limits) -> Array:
        """The target's change over the last period as a velocity; none for a change faster than the
        speed limit: that is a jump (a keyboard step, a hold), approached from where it went."""
        if self.previous_target_enu_m is None:
            return np.zeros(3)
        velocity = (target_enu_m - self.previous_target_enu_m) / dt_s
        return velocity if _norm(velocity) <= limits.max_speed_mps else np.zeros(3)


def _closing_mps(gap_enu_m: Array, dt_s: float, limits: Limits) -> Array:
    """The velocity that closes `gap` as fast as the limits allow while still stopping on it."""
    distance = _norm(gap_enu_m)
    if distance <= 1e-9:
        return np.zeros(3)
    speed = min(limits.max_speed_mps, _stoppable_mps(distance, limits.max_acceleration_mps2, dt_s))
    return gap_enu_m * (speed / distance)


def _stoppable_mps(distance_m: float, max_acceleration_mps2: float, dt_s: float) -> float:
    """The fastest speed for one more period after which braking at the limit, period by period,
    still stops within `distance_m`: the speed v with v dt + dt (n v - a dt n (n + 1) / 2) =
    distance, where n = floor(v / (a dt)) is how many periods of braking it takes."""
    braking_m = max_acceleration_mps2 * dt_s * dt_s  # what a period of braking takes off the way
    periods = math.floor((math.sqrt(1.0 + 8.0 * distance_m / braking_m) - 1.0) / 2.0)
    return distance_m / (dt_s * (periods + 1)) + max_acceleration_mps2 * dt_s * periods / 2.0


def _capped(vector: Array, max_norm: float) -> Array:
    """`vector`, shortened to `max_norm` if it is longer."""
    length = _norm(vector)
    return vector * (max_norm / length) if length > max_norm else vector


def _norm(vector: Array) -> float:
    return float(np.linalg.norm(vector))
