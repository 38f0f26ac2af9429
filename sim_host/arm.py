"""Arm joint control: a rate-limited target and a PD torque per joint (the seed's assumption).

Joints: [arm_yaw, arm_pitch, wrist]; angles in rad, rates in rad/s, torques in N*m. Pure.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim_host.rotation import Vec


@dataclass(frozen=True, slots=True)
class ArmGains:
    stiffness_nm_per_rad: Vec = field(default_factory=lambda: np.array([1.0, 10.0, 3.0]))
    damping_nms_per_rad: Vec = field(default_factory=lambda: np.array([0.02, 0.32, 0.045]))
    max_torque_nm: Vec = field(default_factory=lambda: np.array([1.0, 2.0, 1.0]))
    max_rate_rad_s: float = 1.5


def rate_limited_target(current_rad: Vec, commanded_rad: Vec, max_rate_rad_s: float, dt_s: float) -> Vec:
    """Move the internal target toward the command no faster than max_rate_rad_s."""
    limit = max_rate_rad_s * dt_s
    step = np.minimum(np.maximum(commanded_rad - current_rad, -limit), limit)
    result: Vec = current_rad + step
    return result


def pd_torque_nm(
    angles_rad: Vec, rates_rad_s: Vec, target_rad: Vec, target_rate_rad_s: Vec, gains: ArmGains
) -> Vec:
    torque = gains.stiffness_nm_per_rad * (target_rad - angles_rad) + gains.damping_nms_per_rad * (
        target_rate_rad_s - rates_rad_s
    )
    result: Vec = np.minimum(np.maximum(torque, -gains.max_torque_nm), gains.max_torque_nm)
    return result
