"""Hexarotor control allocation: [thrust, roll, pitch, yaw torque] → six rotor thrusts within limits.

The allocation matrix is constant, so its pseudo-inverse is computed once. On saturation, roll and
pitch torque are kept first (the collective thrust gives way), yaw torque is scaled down last.
Pure: no simulator calls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_host.compiled import kernel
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
    n = inverse.shape[0]
    attitude = np.empty(n)
    for i in range(n):
        attitude[i] = inverse[i, 1] * torque_flu_nm[0] + inverse[i, 2] * torque_flu_nm[1]
    spread = attitude.max() - attitude.min()
    if spread > limit:  # even roll/pitch alone do not fit: keep their direction, shrink them
        attitude *= limit / spread
    thrusts = np.empty(n)
    for i in range(n):
        thrusts[i] = inverse[i, 0] * thrust_n + attitude[i]
    # Shift every rotor by the same amount: the collective thrust gives way, attitude does not.
    thrusts += max(0.0, -thrusts.min())
    thrusts -= max(0.0, thrusts.max() - limit)
    wanted, yaw = np.empty(n), np.empty(n)
    for i in range(n):
        yaw[i] = inverse[i, 3] * torque_flu_nm[2]
        wanted[i] = thrusts[i] + yaw[i]
    if wanted.min() >= 0.0 and wanted.max() <= limit:
        return wanted
    # Yaw last: the largest share of the yaw torque that keeps every rotor within its limits.
    scale = 1.0
    for i in range(n):
        if yaw[i] > 0.0:
            scale = min(scale, (limit - thrusts[i]) / yaw[i])
        elif yaw[i] < 0.0:
            scale = min(scale, -thrusts[i] / yaw[i])
    for i in range(n):
        wanted[i] = min(max(thrusts[i] + max(scale, 0.0) * yaw[i], 0.0), limit)
    return wanted
