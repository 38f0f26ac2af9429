"""The first vehicle controller: a world-frame force for position and the seed's attitude law.

A stand-in until the rotor model and full SE(3) controller land: the position loop asks for a force
applied directly at the centre of mass (no tilting needed), while attitude is held level at the
commanded yaw by tau = -k_R e_R - k_Omega e_Omega + Omega x J Omega (the seed's eq. for tau).
Pure functions: no simulator or network calls.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim_host.rotation import Vec, matrix_from_quaternion, vee, yaw_matrix

GRAVITY_MPS2 = 9.81


@dataclass(frozen=True, slots=True)
class BaseState:
    """Vehicle base state: world ENU position/velocity, [x,y,z,w] body→world, body FLU rates."""

    position_enu_m: Vec
    velocity_enu_mps: Vec
    orientation_xyzw: Vec
    angular_velocity_flu_rps: Vec


@dataclass(frozen=True, slots=True)
class Target:
    position_enu_m: Vec
    velocity_enu_mps: Vec
    yaw_rad: float


@dataclass(frozen=True, slots=True)
class Gains:
    """Per unit mass (position) and per unit inertia (attitude), so they carry over between models."""

    position_per_s2: Vec = field(default_factory=lambda: np.array([4.0, 4.0, 6.0]))
    velocity_per_s: Vec = field(default_factory=lambda: np.array([4.0, 4.0, 5.0]))
    attitude_per_s2: float = 150.0
    rate_per_s: float = 25.0
    max_force_n: float = 115.0  # six rotors at 1500 rad/s: 6 * 8.54858e-06 * 1500**2 N


@dataclass(frozen=True, slots=True)
class Wrench:
    force_enu_n: Vec
    torque_enu_nm: Vec


def control_wrench(
    state: BaseState, target: Target, mass_kg: float, inertia_kgm2: Vec, gains: Gains
) -> Wrench:
    """World-frame force and torque that drive the base to `target` and keep it level."""
    position_error_m = target.position_enu_m - state.position_enu_m
    velocity_error_mps = target.velocity_enu_mps - state.velocity_enu_mps
    acceleration_mps2 = (
        gains.position_per_s2 * position_error_m
        + gains.velocity_per_s * velocity_error_mps
        + np.array([0.0, 0.0, GRAVITY_MPS2])
    )
    force_n = mass_kg * acceleration_mps2
    force_n[2] = max(force_n[2], 0.0)  # rotors push, they do not pull
    magnitude_n = float(np.linalg.norm(force_n))
    if magnitude_n > gains.max_force_n:
        force_n *= gains.max_force_n / magnitude_n

    rotation = matrix_from_quaternion(state.orientation_xyzw)
    rotation_desired = yaw_matrix(target.yaw_rad)
    attitude_error = 0.5 * vee(rotation_desired.T @ rotation - rotation.T @ rotation_desired)
    omega = state.angular_velocity_flu_rps
    inertia = np.diag(inertia_kgm2)
    torque_body_nm = inertia @ (
        -gains.attitude_per_s2 * attitude_error - gains.rate_per_s * omega
    ) + np.cross(omega, inertia @ omega)
    return Wrench(force_n, rotation @ torque_body_nm)
