"""Geometric tracking control on SE(3) (Lee, Leok, McClamroch), as the seed flies its hexarotor.

World ENU (z up), body FLU, quaternions [x, y, z, w]. With e_p = x - x_d and e_v = v - v_d:

    F_d = m (g e3 - K_p e_p - K_v e_v + a_d) - d_hat        desired force, world frame
    f   = (F_d . e3) / (R e3 . e3)                            collective thrust, altitude first (the
                                                              seed writes ||F_d||, Lee F_d . R e3;
                                                              all equal once attitude tracks)
    tau = -k_R e_R - k_W e_W + W x J W - J (W^ R^T R_d W_d)   body torque
    e_R = 1/2 (R_d^T R - R^T R_d)^v,  e_W = W - R^T R_d W_d

d_hat is a momentum-based estimate of the external force (the arm's reaction and any payload), and
tau_hat (subtracted from tau) the same for the external torque (the arm's weight off the axis), so
unknown loads leave no steady error. W_d is the filtered rate of change of R_d.
Pure: the caller passes the controller state in and gets the next one back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim_host.rotation import Vec, cross, matrix_from_quaternion, norm, vee

GRAVITY_MPS2 = 9.81
_E3 = np.array([0.0, 0.0, 1.0])
_MIN_UPRIGHT = 0.5  # cos of 60 deg: never more than double the thrust to hold altitude while tilted


@dataclass(frozen=True, slots=True)
class BaseState:
    """Vehicle base: world ENU position/velocity, [x,y,z,w] body→world, body FLU rates."""

    position_enu_m: Vec
    velocity_enu_mps: Vec
    orientation_xyzw: Vec
    angular_velocity_flu_rps: Vec
    rotation: Vec | None = None  # the 3x3 matrix of orientation_xyzw, if the caller has it

    def rotation_matrix(self) -> Vec:
        return self.rotation if self.rotation is not None else matrix_from_quaternion(self.orientation_xyzw)


@dataclass(frozen=True, slots=True)
class Target:
    position_enu_m: Vec
    velocity_enu_mps: Vec
    yaw_rad: float
    acceleration_enu_mps2: Vec = field(default_factory=lambda: np.zeros(3))


@dataclass(frozen=True, slots=True)
class Gains:
    """Position gains per unit mass, attitude gains per unit inertia (so they carry across models)."""

    position_per_s2: Vec = field(default_factory=lambda: np.array([14.0, 14.0, 25.0]))
    velocity_per_s: Vec = field(default_factory=lambda: np.array([6.5, 6.5, 10.0]))
    attitude_per_s2: Vec = field(default_factory=lambda: np.array([544.0, 544.0, 200.0]))
    rate_per_s: Vec = field(default_factory=lambda: np.array([46.64, 46.64, 30.0]))
    disturbance_bandwidth_rad_s: float = 3.0
    max_disturbance_n: float = 15.0
    torque_disturbance_bandwidth_rad_s: float = 5.0
    max_torque_disturbance_nm: float = 1.0
    desired_rate_filter_s: float = 0.02
    max_desired_rate_rad_s: float = 3.0
    max_tilt_rad: float = 0.7
    min_thrust_per_weight: float = 0.1  # never ask for less (PX4's MPC_THR_MIN): the attitude stays defined


@dataclass(frozen=True, slots=True)
class ControllerState:
    """What the controller remembers between ticks."""

    disturbance_enu_n: Vec = field(default_factory=lambda: np.zeros(3))
    momentum_integral_enu_ns: Vec | None = None  # observer's integral of the applied forces
    torque_disturbance_flu_nm: Vec = field(default_factory=lambda: np.zeros(3))
    angular_momentum_integral_flu_nms: Vec | None = None
    desired_rotation: Vec | None = None
    desired_rate_flu_rps: Vec = field(default_factory=lambda: np.zeros(3))


@dataclass(frozen=True, slots=True)
class Applied:
    """What the rotors actually produced last tick: total force (world) and torque (body)."""

    force_enu_n: Vec
    torque_flu_nm: Vec


@dataclass(frozen=True, slots=True)
class Command:
    thrust_n: float
    torque_flu_nm: Vec
    desired_rotation: Vec


def limit_tilt(force_enu_n: Vec, max_tilt_rad: float, min_vertical_n: float) -> Vec:
    """Shrink the horizontal part of a desired force so it tilts at most max_tilt_rad; the
    vertical part (altitude) is kept whole, but never below min_vertical_n, so that the direction
    (the attitude to fly) stays defined when almost no thrust is asked for (resting on a surface)."""
    vertical = max(float(force_enu_n[2]), min_vertical_n)
    horizontal = norm(force_enu_n[:2])
    allowed = vertical * math.tan(max_tilt_rad)
    if horizontal <= allowed and vertical == force_enu_n[2]:
        return force_enu_n
    scale = min(1.0, allowed / horizontal) if horizontal > 0.0 else 1.0
    return np.array([force_enu_n[0] * scale, force_enu_n[1] * scale, vertical])


def desired_rotation(force_enu_n: Vec, yaw_rad: float) -> Vec:
    """R_d whose body z points along the desired force, with heading yaw_rad."""
    b3 = force_enu_n / norm(force_enu_n)
    heading = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
    b2 = cross(b3, heading)
    b2 /= norm(b2)
    return np.array([cross(b2, b3), b2, b3]).T


def _momentum_observer(
    momentum: Vec,
    integral: Vec | None,
    known_rate: Vec,
    previous_estimate: Vec,
    bandwidth: float,
    limit: float,
    dt_s: float,
) -> tuple[Vec, Vec]:
    """Generalised-momentum observer: d_hat = L (p - integral(known + d_hat) dt), starting at 0."""
    if integral is None:
        integral = momentum.copy()
    integral = integral + (known_rate + previous_estimate) * dt_s
    estimate = np.minimum(np.maximum(bandwidth * (momentum - integral), -limit), limit)
    return estimate, integral


def control(
    state: BaseState,
    target: Target,
    previous: ControllerState,
    applied: Applied,
    mass_kg: float,
    inertia_kgm2: Vec,
    gains: Gains,
    dt_s: float,
) -> tuple[Command, ControllerState]:
    """One tick of the controller; `applied` is what the rotors produced on the previous tick."""
    omega = state.angular_velocity_flu_rps
    inertia = inertia_kgm2  # diagonal
    gyroscopic = cross(omega, inertia * omega)
    disturbance, integral = _momentum_observer(
        mass_kg * state.velocity_enu_mps,
        previous.momentum_integral_enu_ns,
        applied.force_enu_n - mass_kg * GRAVITY_MPS2 * _E3,
        previous.disturbance_enu_n,
        gains.disturbance_bandwidth_rad_s,
        gains.max_disturbance_n,
        dt_s,
    )
    torque_disturbance, angular_integral = _momentum_observer(
        inertia * omega,
        previous.angular_momentum_integral_flu_nms,
        applied.torque_flu_nm - gyroscopic,
        previous.torque_disturbance_flu_nm,
        gains.torque_disturbance_bandwidth_rad_s,
        gains.max_torque_disturbance_nm,
        dt_s,
    )
    position_error = state.position_enu_m - target.position_enu_m
    velocity_error = state.velocity_enu_mps - target.velocity_enu_mps
    force = limit_tilt(
        mass_kg
        * (
            GRAVITY_MPS2 * _E3
            - gains.position_per_s2 * position_error
            - gains.velocity_per_s * velocity_error
            + target.acceleration_enu_mps2
        )
        - disturbance,
        gains.max_tilt_rad,
        gains.min_thrust_per_weight * mass_kg * GRAVITY_MPS2,
    )
    rotation = state.rotation_matrix()
    rotation_d = desired_rotation(force, target.yaw_rad)
    # Altitude first: the thrust whose vertical part is the desired one at the *actual* tilt.
    thrust_n = max(float(force[2]) / max(float(rotation[2, 2]), _MIN_UPRIGHT), 0.0)

    rate_d = previous.desired_rate_flu_rps
    if previous.desired_rotation is not None:
        step = previous.desired_rotation.T @ rotation_d
        limit = gains.max_desired_rate_rad_s
        raw = np.minimum(np.maximum(vee(0.5 * (step - step.T)) / dt_s, -limit), limit)
        blend = dt_s / (gains.desired_rate_filter_s + dt_s)
        rate_d = rate_d + blend * (raw - rate_d)

    relative = rotation.T @ rotation_d  # R^T R_d, so R_d^T R is its transpose
    attitude_error = 0.5 * vee(relative.T - relative)
    rate_d_body = relative @ rate_d
    rate_error = omega - rate_d_body
    torque = (
        inertia * (-gains.attitude_per_s2 * attitude_error - gains.rate_per_s * rate_error)
        + gyroscopic
        - inertia * cross(omega, rate_d_body)
        - torque_disturbance
    )
    next_state = ControllerState(
        disturbance, integral, torque_disturbance, angular_integral, rotation_d, rate_d
    )
    return Command(thrust_n, torque, rotation_d), next_state
