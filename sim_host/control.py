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

from sim_host.compiled import clip, kernel, matvec3, tmatmul3
from sim_host.rotation import Vec, cross, matrix_from_quaternion, norm

GRAVITY_MPS2 = 9.81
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


# The controller's memory between ticks, one array: the force observer's estimate and integral, the
# torque observer's, the previous desired attitude R_d (row-major) and the filtered desired rate.
DISTURBANCE, INTEGRAL = slice(0, 3), slice(3, 6)
TORQUE_DISTURBANCE, ANGULAR_INTEGRAL = slice(6, 9), slice(9, 12)
DESIRED_ROTATION, DESIRED_RATE = slice(12, 21), slice(21, 24)
MEMORY_SIZE = 24


@dataclass(frozen=True, slots=True)
class ControllerState:
    """What the controller remembers between ticks (`memory`, laid out as above); None before its
    first tick, when the observers start from the vehicle's momentum and there is no previous R_d."""

    memory: Vec | None = None

    @property
    def disturbance_enu_n(self) -> Vec:
        return np.zeros(3) if self.memory is None else self.memory[DISTURBANCE]

    @property
    def torque_disturbance_flu_nm(self) -> Vec:
        return np.zeros(3) if self.memory is None else self.memory[TORQUE_DISTURBANCE]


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


@kernel
def limit_tilt(force_enu_n: Vec, max_tilt_rad: float, min_vertical_n: float) -> Vec:
    """Shrink the horizontal part of a desired force so it tilts at most max_tilt_rad; the
    vertical part (altitude) is kept whole, but never below min_vertical_n, so that the direction
    (the attitude to fly) stays defined when almost no thrust is asked for (resting on a surface)."""
    vertical = max(force_enu_n[2], min_vertical_n)
    horizontal = math.hypot(force_enu_n[0], force_enu_n[1])
    allowed = vertical * math.tan(max_tilt_rad)
    scale = min(1.0, allowed / horizontal) if horizontal > 0.0 else 1.0
    return np.array([force_enu_n[0] * scale, force_enu_n[1] * scale, vertical])


@kernel
def desired_rotation(force_enu_n: Vec, yaw_rad: float) -> Vec:
    """R_d whose body z points along the desired force, with heading yaw_rad."""
    b3 = force_enu_n / norm(force_enu_n)
    heading = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
    b2 = cross(b3, heading)
    b2 = b2 / norm(b2)
    b1 = cross(b2, b3)
    rotation_d = np.empty((3, 3))
    rotation_d[:, 0] = b1
    rotation_d[:, 1] = b2
    rotation_d[:, 2] = b3
    return rotation_d


@kernel
def _momentum_observer(
    momentum: Vec,
    integral: Vec,
    known_rate: Vec,
    previous_estimate: Vec,
    bandwidth: float,
    limit: float,
    dt_s: float,
) -> tuple[Vec, Vec]:
    """Generalised-momentum observer: d_hat = L (p - integral(known + d_hat) dt), starting at 0."""
    integral = integral + (known_rate + previous_estimate) * dt_s
    return clip(bandwidth * (momentum - integral), -limit, limit), integral


@kernel
def _vee_of_antisymmetric(m: Vec) -> Vec:
    """vee(m - m.T)"""
    return np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])


@kernel
def _force(
    position: Vec,
    velocity: Vec,
    target_position: Vec,
    target_velocity: Vec,
    target_acceleration: Vec,
    disturbance: Vec,
    integral: Vec,
    applied_force: Vec,
    mass_kg: float,
    kp: Vec,
    kv: Vec,
    bandwidth: float,
    max_disturbance: float,
    max_tilt: float,
    min_thrust_per_weight: float,
    dt_s: float,
) -> tuple[Vec, Vec, Vec]:
    """The force to make, world frame: weight plus PD on the position and velocity errors with the
    acceleration feed-forward, less the observed disturbance, within the tilt limit; and the force
    observer's next memory (disturbance, integral)."""
    weight = np.array([0.0, 0.0, mass_kg * GRAVITY_MPS2])
    disturbance, integral = _momentum_observer(
        mass_kg * velocity, integral, applied_force - weight, disturbance, bandwidth, max_disturbance, dt_s
    )
    wanted = weight + mass_kg * (
        target_acceleration - kp * (position - target_position) - kv * (velocity - target_velocity)
    )
    force = limit_tilt(wanted - disturbance, max_tilt, min_thrust_per_weight * mass_kg * GRAVITY_MPS2)
    return force, disturbance, integral


@kernel
def _torque(
    rotation: Vec,
    omega: Vec,
    rotation_d: Vec,
    rotation_d_previous: Vec,
    rate_d: Vec,
    first: bool,
    torque_disturbance: Vec,
    angular_integral: Vec,
    applied_torque: Vec,
    inertia: Vec,
    katt: Vec,
    krate: Vec,
    torque_bandwidth: float,
    max_torque_disturbance: float,
    rate_filter_s: float,
    max_rate: float,
    dt_s: float,
) -> tuple[Vec, Vec, Vec, Vec]:
    """The body torque that turns R onto R_d (the seed's SO(3) law, with the desired rate from R_d's
    change, filtered), less the observed torque disturbance; and the torque observer's and the rate
    filter's next memory."""
    gyroscopic = cross(omega, inertia * omega)
    torque_disturbance, angular_integral = _momentum_observer(
        inertia * omega,
        angular_integral,
        applied_torque - gyroscopic,
        torque_disturbance,
        torque_bandwidth,
        max_torque_disturbance,
        dt_s,
    )
    if not first:
        step = tmatmul3(rotation_d_previous, rotation_d)
        raw = clip(0.5 * _vee_of_antisymmetric(step) / dt_s, -max_rate, max_rate)
        rate_d = rate_d + dt_s / (rate_filter_s + dt_s) * (raw - rate_d)
    relative = tmatmul3(rotation, rotation_d)  # R^T R_d, so R_d^T R is its transpose
    attitude_error = -0.5 * _vee_of_antisymmetric(relative)
    rate_d_body = matvec3(relative, rate_d)
    torque = (
        inertia * (-katt * attitude_error - krate * (omega - rate_d_body))
        + gyroscopic
        - inertia * cross(omega, rate_d_body)
        - torque_disturbance
    )
    return torque, torque_disturbance, angular_integral, rate_d


@kernel
def law(
    position: Vec,
    velocity: Vec,
    rotation: Vec,
    omega: Vec,
    target: Vec,
    yaw_rad: float,
    memory: Vec,
    first: bool,
    applied_force: Vec,
    applied_torque: Vec,
    constants: Vec,
    dt_s: float,
) -> Vec:
    """The law of control() on plain arrays: the thrust, the body torque and the next memory,
    concatenated (28 numbers). `target`: position, velocity and acceleration (9); `memory`: the
    previous tick's, ignored on the `first`; `constants`: law_constants()."""
    mass_kg, inertia, kp, kv = constants[0], constants[1:4], constants[4:7], constants[7:10]
    katt, krate = constants[10:13], constants[13:16]
    bandwidth, max_disturbance, torque_bandwidth, max_torque_disturbance = constants[16:20]
    rate_filter_s, max_rate, max_tilt, min_thrust_per_weight = constants[20:24]
    if first:
        memory = np.zeros(MEMORY_SIZE)
        memory[INTEGRAL] = mass_kg * velocity
        memory[ANGULAR_INTEGRAL] = inertia * omega
    force, disturbance, integral = _force(
        position, velocity, target[0:3], target[3:6], target[6:9], memory[DISTURBANCE], memory[INTEGRAL],
        applied_force, mass_kg, kp, kv, bandwidth, max_disturbance, max_tilt, min_thrust_per_weight, dt_s,
    )  # fmt: skip
    rotation_d = desired_rotation(force, yaw_rad)
    # Altitude first: the thrust whose vertical part is the desired one at the *actual* tilt.
    thrust_n = max(force[2] / max(rotation[2, 2], _MIN_UPRIGHT), 0.0)
    torque, torque_disturbance, angular_integral, rate_d = _torque(
        rotation, omega, rotation_d, memory[DESIRED_ROTATION].reshape(3, 3), memory[DESIRED_RATE], first,
        memory[TORQUE_DISTURBANCE], memory[ANGULAR_INTEGRAL], applied_torque, inertia, katt, krate,
        torque_bandwidth, max_torque_disturbance, rate_filter_s, max_rate, dt_s,
    )  # fmt: skip
    out = np.empty(4 + MEMORY_SIZE)
    out[0] = thrust_n
    out[1:4] = torque
    after = out[4:]
    after[DISTURBANCE], after[INTEGRAL] = disturbance, integral
    after[TORQUE_DISTURBANCE], after[ANGULAR_INTEGRAL] = torque_disturbance, angular_integral
    after[DESIRED_ROTATION], after[DESIRED_RATE] = rotation_d.ravel(), rate_d
    return out


def law_constants(mass_kg: float, inertia_kgm2: Vec, gains: Gains) -> Vec:
    """What the law reads but never changes, in one array (a controller builds it once: passing the
    gains one by one cost the call ≈ 20 arguments to dispatch each tick)."""
    vectors = (
        inertia_kgm2,
        gains.position_per_s2,
        gains.velocity_per_s,
        gains.attitude_per_s2,
        gains.rate_per_s,
    )
    scalars = [
        gains.disturbance_bandwidth_rad_s,
        gains.max_disturbance_n,
        gains.torque_disturbance_bandwidth_rad_s,
        gains.max_torque_disturbance_nm,
        gains.desired_rate_filter_s,
        gains.max_desired_rate_rad_s,
        gains.max_tilt_rad,
        gains.min_thrust_per_weight,
    ]
    return np.concatenate(([mass_kg], *vectors, scalars)).astype(np.float64)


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
    """One tick of the controller; `applied` is what the rotors produced on the previous tick.
    The inertia is the diagonal of the body's inertia matrix."""
    constants = law_constants(mass_kg, inertia_kgm2, gains)
    return control_with(state, target, previous, applied, constants, dt_s)


def control_with(
    state: BaseState,
    target: Target,
    previous: ControllerState,
    applied: Applied,
    constants: Vec,
    dt_s: float,
) -> tuple[Command, ControllerState]:
    """control() with its mass, inertia and gains as law_constants() gives them."""
    packed = law(
        state.position_enu_m,
        state.velocity_enu_mps,
        state.rotation_matrix(),
        state.angular_velocity_flu_rps,
        target_array(target),
        target.yaw_rad,
        np.zeros(MEMORY_SIZE) if previous.memory is None else previous.memory,
        previous.memory is None,
        applied.force_enu_n,
        applied.torque_flu_nm,
        constants,
        dt_s,
    )
    memory = packed[4:]
    command = Command(float(packed[0]), packed[1:4], memory[DESIRED_ROTATION].reshape(3, 3))
    return command, ControllerState(memory)


def target_array(target: Target) -> Vec:
    """A target's position, velocity and acceleration in one array, as law() reads them."""
    return np.concatenate((target.position_enu_m, target.velocity_enu_mps, target.acceleration_enu_mps2))
