"""Arm joint control: a rate-limited target and a PD torque per joint (the seed's assumption).

Joints: [arm_yaw, arm_pitch, wrist]; angles in rad, rates in rad/s, torques in N*m. Pure.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim_host.compiled import clip, kernel
from sim_host.rotation import Vec


@dataclass(frozen=True, slots=True)
class ArmGains:
    stiffness_nm_per_rad: Vec = field(default_factory=lambda: np.array([1.0, 10.0, 3.0]))
    damping_nms_per_rad: Vec = field(default_factory=lambda: np.array([0.02, 0.32, 0.045]))
    max_torque_nm: Vec = field(default_factory=lambda: np.array([1.0, 2.0, 1.0]))
    max_rate_rad_s: float = 1.5


@kernel
def rate_limited_target(current_rad: Vec, commanded_rad: Vec, max_rate_rad_s: float, dt_s: float) -> Vec:
    """Move the internal target toward the command no faster than max_rate_rad_s."""
    limit = max_rate_rad_s * dt_s
    return current_rad + clip(commanded_rad - current_rad, -limit, limit)


@kernel
def _pd(
    angles_rad: Vec,
    rates_rad_s: Vec,
    target_rad: Vec,
    target_rate_rad_s: Vec,
    stiffness_nm_per_rad: Vec,
    damping_nms_per_rad: Vec,
    max_torque_nm: Vec,
) -> Vec:
    torque = stiffness_nm_per_rad * (target_rad - angles_rad) + damping_nms_per_rad * (
        target_rate_rad_s - rates_rad_s
    )
    return clip(torque, -max_torque_nm, max_torque_nm)


def tick(
    angles_rad: Vec, rates_rad_s: Vec, target_rad: Vec, goal_rad: Vec, gains: ArmGains, dt_s: float
) -> tuple[Vec, Vec]:
    """One tick of the arm: the target moved toward the goal (rate limited) and the PD torque that
    tracks it (and its rate)."""
    packed = _tick(
        angles_rad,
        rates_rad_s,
        target_rad,
        goal_rad,
        gains.max_rate_rad_s,
        gains.stiffness_nm_per_rad,
        gains.damping_nms_per_rad,
        gains.max_torque_nm,
        dt_s,
    )
    joints = len(angles_rad)
    return packed[:joints], packed[joints:]


@kernel
def _tick(
    angles_rad: Vec,
    rates_rad_s: Vec,
    target_rad: Vec,
    goal_rad: Vec,
    max_rate_rad_s: float,
    stiffness_nm_per_rad: Vec,
    damping_nms_per_rad: Vec,
    max_torque_nm: Vec,
    dt_s: float,
) -> Vec:
    """The moved target and the torque, concatenated (one array back to Python, not two)."""
    moved = rate_limited_target(target_rad, goal_rad, max_rate_rad_s, dt_s)
    rate = (moved - target_rad) / dt_s
    torque = _pd(
        angles_rad, rates_rad_s, moved, rate, stiffness_nm_per_rad, damping_nms_per_rad, max_torque_nm
    )
    return np.concatenate((moved, torque))
