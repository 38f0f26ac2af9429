"""Hexarotor control allocation: [thrust, roll, pitch, yaw torque] → six rotor thrusts within limits.

The allocation matrix is constant, so its pseudo-inverse is computed once. On saturation, roll and
pitch torque are kept first (the collective thrust gives way), yaw torque is scaled down last.
Pure: no simulator calls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_host.compiled import clip, kernel
from sim_host.rotation import Vec
from sim_host.vehicle import Airframe


@dataclass(frozen=True, slots=True)
class Allocator:
    inverse: Vec  # 6x4 pseudo-inverse of the allocation matrix
    max_thrust_n: float

    @classmethod
    def for_airframe(cls, airframe: Airframe) -> Allocator:
        inverse: Vec = np.linalg.pinv(airframe.allocation_matrix()).astype(np.float64)
        return cls(inverse, airframe.rotor.max_thrust_n)

    def rotor_thrusts(self, thrust_n: float, torque_flu_nm: Vec) -> Vec:
        """Six rotor thrusts in [0, max]; attitude torque before collective thrust before yaw."""
        thrusts: Vec = allocate(self.inverse, self.max_thrust_n, thrust_n, torque_flu_nm)
        return thrusts


@kernel
def allocate(inverse: Vec, limit: float, thrust_n: float, torque_flu_nm: Vec) -> Vec:
    """Allocator.rotor_thrusts on plain numbers (sim_host/drive.py chains it with the motors)."""
    attitude = inverse[:, 1] * torque_flu_nm[0] + inverse[:, 2] * torque_flu_nm[1]
    spread = attitude.max() - attitude.min()
    if spread > limit:  # even roll/pitch alone do not fit: keep their direction, shrink them
        attitude = attitude * (limit / spread)
    thrusts = inverse[:, 0] * thrust_n + attitude
    # Shift every rotor by the same amount: the collective thrust gives way, attitude does not.
    thrusts = thrusts + max(0.0, -thrusts.min())
    thrusts = thrusts - max(0.0, thrusts.max() - limit)
    yaw = inverse[:, 3] * torque_flu_nm[2]
    wanted: Vec = thrusts + yaw
    if wanted.min() >= 0.0 and wanted.max() <= limit:
        return wanted
    # Yaw last: the largest share of the yaw torque that keeps every rotor within its limits.
    scale = 1.0
    for i in range(len(yaw)):
        if yaw[i] > 0.0:
            scale = min(scale, (limit - thrusts[i]) / yaw[i])
        elif yaw[i] < 0.0:
            scale = min(scale, -thrusts[i] / yaw[i])
    return clip(thrusts + max(scale, 0.0) * yaw, 0.0, limit)
