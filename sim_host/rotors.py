"""Rotor dynamics: first-order motor lag toward the commanded speed, thrust and reaction torque.

Pure: speeds in rad/s, thrusts in N, torques in N*m about body z.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from sim_host.rotation import Vec
from sim_host.vehicle import Airframe, RotorParams


def commanded_speeds_rad_s(thrusts_n: Vec, rotor: RotorParams) -> Vec:
    """Speeds that produce `thrusts_n` at steady state (T = k * omega**2), capped at the maximum."""
    speeds: Vec = np.sqrt(np.maximum(thrusts_n, 0.0) / rotor.thrust_coefficient_n_per_rad2s2)
    return np.minimum(speeds, rotor.max_speed_rad_s)


def step_speeds_rad_s(speeds: Vec, commanded: Vec, rotor: RotorParams, dt_s: float) -> Vec:
    """Exact first-order lag over dt with the up or down time constant, per rotor."""
    decay = np.where(
        commanded > speeds, _decay(rotor.time_constant_up_s, dt_s), _decay(rotor.time_constant_down_s, dt_s)
    )
    result: Vec = commanded + (speeds - commanded) * decay
    return result


@functools.cache
def _decay(time_constant_s: float, dt_s: float) -> float:
    return math.exp(-dt_s / time_constant_s)


def lag_compensated_rad_s(desired: Vec, previous_desired: Vec, rotor: RotorParams, dt_s: float) -> Vec:
    """Speed command with a lead that cancels the motor's first-order lag (as an ESC speed loop
    would): omega_cmd = omega_d + tau * d(omega_d)/dt, within [0, max]. Without it the slow spin-down
    (25 ms) leaves extra thrust whenever the vehicle levels out, and it climbs."""
    rate = (desired - previous_desired) / dt_s
    time_constant = np.where(rate > 0, rotor.time_constant_up_s, rotor.time_constant_down_s)
    result: Vec = np.minimum(np.maximum(desired + time_constant * rate, 0.0), rotor.max_speed_rad_s)
    return result


def thrusts_n(speeds: Vec, rotor: RotorParams) -> Vec:
    result: Vec = rotor.thrust_coefficient_n_per_rad2s2 * speeds**2
    return result


def yaw_reaction_nm(thrusts: Vec, airframe: Airframe) -> float:
    return float(airframe.yaw_torque_signs() @ thrusts) * airframe.rotor.moment_constant_m


def hover_speed_rad_s(mass_kg: float, gravity_mps2: float, airframe: Airframe) -> float:
    """Rotor speed at which six equal rotors carry `mass_kg`."""
    per_rotor_n = mass_kg * gravity_mps2 / len(airframe.rotors)
    return float(np.sqrt(per_rotor_n / airframe.rotor.thrust_coefficient_n_per_rad2s2))
