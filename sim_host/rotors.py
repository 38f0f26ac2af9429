"""Rotor dynamics: first-order motor lag toward the commanded speed, thrust and reaction torque.

Pure: speeds in rad/s, thrusts in N, torques in N*m about body z.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from sim_host.compiled import kernel
from sim_host.rotation import Vec
from sim_host.vehicle import Airframe, RotorParams


@functools.cache
def decay(time_constant_s: float, dt_s: float) -> float:
    return math.exp(-dt_s / time_constant_s)


def tick(
    wanted_n: Vec | None, previous_desired: Vec, speeds: Vec, rotor: RotorParams, dt_s: float
) -> tuple[Vec, Vec, Vec]:
    """One tick of the motors toward the `wanted_n` thrusts, or spinning down with `None` (motors
    off): the desired speeds (for next tick's lead), the speeds reached and their thrusts."""
    return lagged_tick(
        np.zeros_like(speeds) if wanted_n is None else wanted_n,
        wanted_n is not None,
        previous_desired,
        speeds,
        rotor.thrust_coefficient_n_per_rad2s2,
        rotor.max_speed_rad_s,
        rotor.time_constant_up_s,
        rotor.time_constant_down_s,
        decay(rotor.time_constant_up_s, dt_s),
        decay(rotor.time_constant_down_s, dt_s),
        dt_s,
    )


@kernel
def lagged_tick(
    wanted_n: Vec,
    on: bool,
    previous_desired: Vec,
    speeds: Vec,
    coefficient: float,
    max_speed_rad_s: float,
    time_constant_up_s: float,
    time_constant_down_s: float,
    decay_up: float,
    decay_down: float,
    dt_s: float,
) -> tuple[Vec, Vec, Vec]:
    """tick() on plain numbers (sim_host/drive.py chains it with the allocation), rotor by rotor."""
    desired, reached, thrusts = np.empty_like(speeds), np.empty_like(speeds), np.empty_like(speeds)
    for i in range(len(speeds)):
        desired[i] = commanded = _commanded(wanted_n[i], coefficient, max_speed_rad_s)
        if on:
            commanded = _lead(
                commanded,
                previous_desired[i],
                time_constant_up_s,
                time_constant_down_s,
                max_speed_rad_s,
                dt_s,
            )
        reached[i] = _lagged(speeds[i], commanded, decay_up, decay_down)
        thrusts[i] = coefficient * reached[i] ** 2
    return desired, reached, thrusts


@kernel
def resultant(thrusts_n: Vec, allocation_matrix: Vec) -> tuple[float, Vec]:
    """What the rotors' thrusts add up to at the base origin: the collective thrust along body z (N)
    and the body torque [roll, pitch, yaw] (N*m, the yaw part being the rotors' reaction torque),
    through the airframe's 4x6 allocation matrix."""
    produced = np.zeros(4)
    for row in range(4):
        for rotor in range(len(thrusts_n)):
            produced[row] += allocation_matrix[row, rotor] * thrusts_n[rotor]
    return produced[0], produced[1:]


@kernel
def _commanded(thrust_n: float, coefficient: float, max_speed_rad_s: float) -> float:
    """The speed that produces `thrust_n` at steady state (T = k * omega**2), capped at the maximum."""
    return min(math.sqrt(max(thrust_n, 0.0) / coefficient), max_speed_rad_s)


@kernel
def _lagged(speed: float, commanded: float, decay_up: float, decay_down: float) -> float:
    """Exact first-order lag over a tick with the up or down time constant."""
    return commanded + (speed - commanded) * (decay_up if commanded > speed else decay_down)


@kernel
def _lead(
    desired: float,
    previous: float,
    time_constant_up_s: float,
    time_constant_down_s: float,
    top: float,
    dt_s: float,
) -> float:
    """Speed command with a lead that cancels the motor's first-order lag (as an ESC speed loop
    would): omega_cmd = omega_d + tau * d(omega_d)/dt, within [0, max]. Without it the slow spin-down
    (25 ms) leaves extra thrust whenever the vehicle levels out, and it climbs."""
    rate = (desired - previous) / dt_s
    time_constant = time_constant_up_s if rate > 0.0 else time_constant_down_s
    return min(max(desired + time_constant * rate, 0.0), top)


def hover_speed_rad_s(mass_kg: float, gravity_mps2: float, airframe: Airframe) -> float:
    """Rotor speed at which six equal rotors carry `mass_kg`."""
    per_rotor_n = mass_kg * gravity_mps2 / len(airframe.rotors)
    return float(np.sqrt(per_rotor_n / airframe.rotor.thrust_coefficient_n_per_rad2s2))
