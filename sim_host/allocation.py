"""Hexarotor control allocation: [thrust, roll, pitch, yaw torque] → six rotor thrusts within limits.

The allocation matrix is constant, so its pseudo-inverse is computed once. On saturation, roll and
pitch torque are kept first (the collective thrust gives way), yaw torque is scaled down last.
Pure: no simulator calls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
        limit = self.max_thrust_n
        attitude = self.inverse[:, 1:3] @ torque_flu_nm[:2]
        spread = float(attitude.max() - attitude.min())
        if spread > limit:  # even roll/pitch alone do not fit: keep their direction, shrink them
            attitude *= limit / spread
        thrusts = self.inverse[:, 0] * thrust_n + attitude
        # Shift every rotor by the same amount: the collective thrust gives way, attitude does not.
        thrusts += max(0.0, -float(thrusts.min()))
        thrusts -= max(0.0, float(thrusts.max()) - limit)
        yaw = self.inverse[:, 3] * float(torque_flu_nm[2])
        wanted = thrusts + yaw
        if wanted.min() >= 0.0 and wanted.max() <= limit:
            return wanted
        # Yaw last: the largest share of the yaw torque that keeps every rotor within its limits.
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(yaw > 0, (limit - thrusts) / yaw, np.where(yaw < 0, -thrusts / yaw, np.inf))
        scale = float(np.clip(room.min(), 0.0, 1.0))
        result: Vec = np.minimum(np.maximum(thrusts + scale * yaw, 0.0), limit)
        return result
