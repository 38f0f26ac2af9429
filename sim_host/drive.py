"""The motors' tick in one compiled call: allocation, motor lag, the rotors' resultant, and that
wrench moved to the centre of mass for PyBullet.

The parts live and are tested in their own modules (`sim_host/allocation.py`, `sim_host/rotors.py`);
this chains them for the tick, which would otherwise go from Python to compiled code and back four
times, with a Python wrapper around each (together ≈ 10 µs of a ≈ 115 µs tick). The arithmetic is
the parts' own, in the same order, so every flight figure is the same to the last bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_host.allocation import Allocator, allocate
from sim_host.compiled import kernel, matvec3
from sim_host.rotation import Vec, cross
from sim_host.rotors import decay, lagged_tick, resultant
from sim_host.vehicle import Airframe


@dataclass(frozen=True, slots=True)
class Driven:
    """What one tick of the motors gives: the speeds (desired, for the next tick's lead, and reached),
    the rotor thrusts, and their resultant as PyBullet takes it and as the controller reads it."""

    desired_speeds_rad_s: Vec
    speeds_rad_s: Vec
    thrusts_n: Vec
    com_enu_m: Vec  # where the force acts: the centre of mass, world ENU
    force_enu_n: Vec  # the rotors' total force, world ENU
    torque_com_enu_nm: Vec  # their torque about the centre of mass, world ENU
    torque_flu_nm: Vec  # their torque about the base origin, body FLU


@dataclass(frozen=True, slots=True)
class Drive:
    """The airframe's constants for the tick, read once."""

    inverse: Vec  # the allocation's 6x4 pseudo-inverse
    allocation_matrix: Vec  # 4x6: rotor thrusts → collective thrust and body torque
    rotor: Vec  # [k, max speed, tau up, tau down, decay up, decay down, dt, max thrust]
    com_offset_m: Vec  # base origin → centre of mass, body frame

    @classmethod
    def for_airframe(cls, airframe: Airframe, com_offset_m: Vec, dt_s: float) -> Drive:
        rotor = airframe.rotor
        up_s, down_s = rotor.time_constant_up_s, rotor.time_constant_down_s
        constants = [rotor.thrust_coefficient_n_per_rad2s2, rotor.max_speed_rad_s, up_s, down_s]
        constants += [decay(up_s, dt_s), decay(down_s, dt_s), dt_s, rotor.max_thrust_n]
        inverse = Allocator.for_airframe(airframe).inverse
        return cls(inverse, airframe.allocation_matrix(), np.array(constants), np.array(com_offset_m))

    def tick(
        self,
        command: tuple[float, Vec] | None,
        desired_speeds_rad_s: Vec,
        speeds_rad_s: Vec,
        origin_enu_m: Vec,
        rotation: Vec,
    ) -> Driven:
        """One tick toward the (thrust N, body torque N*m) `command`, or spinning down with None."""
        on = command is not None
        thrust_n, torque_flu_nm = command if command is not None else (0.0, np.zeros(3))
        packed = _drive(
            on,
            thrust_n,
            torque_flu_nm,
            self.inverse,
            self.allocation_matrix,
            self.rotor,
            desired_speeds_rad_s,
            speeds_rad_s,
            origin_enu_m,
            rotation,
            self.com_offset_m,
        )
        n = len(speeds_rad_s)
        return Driven(
            packed[:n],
            packed[n : 2 * n],
            packed[2 * n : 3 * n],
            packed[3 * n : 3 * n + 3],
            packed[3 * n + 3 : 3 * n + 6],
            packed[3 * n + 6 : 3 * n + 9],
            packed[3 * n + 9 :],
        )


@kernel
def _drive(
    on: bool,
    thrust_n: float,
    torque_flu_nm: Vec,
    inverse: Vec,
    allocation_matrix: Vec,
    rotor: Vec,
    previous_desired: Vec,
    speeds: Vec,
    origin_enu_m: Vec,
    rotation: Vec,
    com_offset_m: Vec,
) -> Vec:
    """Driven's fields end to end in one array: returning one array rather than seven saves the
    ≈ 0.6 µs that handing each back to Python costs."""
    k, top, up_s, down_s, decay_up, decay_down, dt_s, max_thrust_n = rotor
    wanted = allocate(inverse, max_thrust_n, thrust_n, torque_flu_nm) if on else np.zeros_like(speeds)
    desired, reached, thrusts = lagged_tick(
        wanted, on, previous_desired, speeds, k, top, up_s, down_s, decay_up, decay_down, dt_s
    )
    total_n, torque_body = resultant(thrusts, allocation_matrix)
    # The thrust along body z and the body torque at the base origin → about the centre of mass.
    torque_com = torque_body - cross(com_offset_m, np.array([0.0, 0.0, total_n]))
    com = origin_enu_m + matvec3(rotation, com_offset_m)
    force = rotation[:, 2] * total_n
    return np.concatenate((desired, reached, thrusts, com, force, matvec3(rotation, torque_com), torque_body))
