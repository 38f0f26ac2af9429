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
        scale = 1.0
        for base, extra in zip(thrusts, yaw, strict=True):
            if extra > 0 and base + extra > limit:
                scale = min(scale, (limit - base) / extra)
            elif extra < 0 and base + extra < 0:
                scale = min(scale, -base / extra)
        result: Vec = np.clip(thrusts + max(scale, 0.0) * yaw, 0.0, limit)
        return result
