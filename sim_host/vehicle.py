"""The vehicle's facts in one place: the seed's airframe (PX4 Typhoon H480 hexarotor numbers, as
PX4's Gazebo model `typhoon_h480.sdf` has them), its rotors and motors, and the arm's gripper.

Body frame FLU (x forward, y left, z up), origin at the base link; lengths in m, masses in kg.
The URDF (sim_host/model/aerial_manipulator.urdf) is what PyBullet simulates; tests/test_vehicle.py
checks that it agrees with every number here. The arm's joint names and ranges, which the operator
and the avatar need too, are in schemas/vehicle_limits.py; the arm's PD gains in sim_host/arm.py.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from schemas.vehicle_limits import ARM_JOINTS as ARM_JOINTS
from schemas.vehicle_limits import FINGER_JOINTS as FINGER_JOINTS
from sim_host.rotation import Vec

BASE_MASS_KG = 2.02  # the H480's body with its rotors and legs' mounts (the arm's links are apart)
BASE_INERTIA_KGM2 = (0.011, 0.015, 0.021)  # diagonal, about the base link's origin
FINGER_LINKS = ("finger_left_link", "finger_right_link")
GRIPPER_LINK = "gripper_base_link"
FINGER_OPEN_M = 0.035  # each finger's travel: the prismatic joint's upper limit
FINGER_PAD_OFFSET_M = 0.01  # opening between the pads when both finger joints are at 0
FINGER_MAX_FORCE_N = 10.0  # each finger's motor force (the joint's effort limit)


@dataclass(frozen=True, slots=True)
class Rotor:
    position_flu_m: tuple[float, float, float]
    spins_ccw: bool  # seen from above; a ccw rotor pushes the body clockwise (negative yaw torque)

    @property
    def yaw_torque_sign(self) -> float:
        return -1.0 if self.spins_ccw else 1.0


TYPHOON_H480_ROTORS = (
    Rotor((-0.2094, 0.1228, 0.0822), spins_ccw=False),
    Rotor((0.2114, -0.1198, 0.0822), spins_ccw=True),
    Rotor((-0.2094, -0.1228, 0.0822), spins_ccw=True),
    Rotor((0.2114, 0.1198, 0.0822), spins_ccw=False),
    Rotor((-0.0019, 0.2427, 0.0822), spins_ccw=True),
    Rotor((-0.0019, -0.2427, 0.0822), spins_ccw=False),
)


@dataclass(frozen=True, slots=True)
class RotorParams:
    """Gazebo motor-model parameters, identical for all six rotors."""

    thrust_coefficient_n_per_rad2s2: float = 8.54858e-06  # T = k * omega**2
    moment_constant_m: float = 0.06  # reaction torque = 0.06 * T
    max_speed_rad_s: float = 1500.0
    time_constant_up_s: float = 0.0125
    time_constant_down_s: float = 0.025

    @property
    def max_thrust_n(self) -> float:
        return self.thrust_coefficient_n_per_rad2s2 * self.max_speed_rad_s**2


@dataclass(frozen=True, slots=True)
class Airframe:
    rotors: tuple[Rotor, ...] = TYPHOON_H480_ROTORS
    rotor: RotorParams = RotorParams()

    def allocation_matrix(self) -> Vec:
        """4x6 map from rotor thrusts (N) to [collective thrust N, roll, pitch, yaw torque N*m]."""
        columns = []
        for rotor in self.rotors:
            x, y, _ = rotor.position_flu_m
            columns.append([1.0, y, -x, rotor.yaw_torque_sign * self.rotor.moment_constant_m])
        return np.array(columns).T

    def yaw_torque_signs(self) -> Vec:
        return np.array([rotor.yaw_torque_sign for rotor in self.rotors])

    def rotor_positions_flu_m(self) -> Vec:
        return np.array([rotor.position_flu_m for rotor in self.rotors])
