"""The flight controllers the sim can fly with, behind one small interface.

A controller is built for a vehicle (its mass and inertia) and then, each tick, takes the vehicle's
state, the target to track and what the rotors produced on the previous tick, and returns the
wrench to make: collective thrust along body z and body torque (as RotorPy's controller template:
state and flat output in, control input out). It keeps its own memory; `reset()` forgets it (the
motors stopped). The sim's allocation turns the wrench into rotor thrusts, whatever controller made it.

    geometric     the seed's SE(3) tracking law with disturbance observers (sim_host/control.py)
    cascaded-pid  PX4's multicopter cascade: position P, velocity PID, attitude P, rate PID

To add one: a class with `update` and `reset` as `Controller` says, and an entry in CONTROLLERS;
`sim-bench --controller NAME` then flies it through the same scenarios.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from sim_host.control import (
    GRAVITY_MPS2,
    Applied,
    BaseState,
    Command,
    ControllerState,
    Gains,
    Target,
    control_with,
    desired_rotation,
    law_constants,
    limit_tilt,
)
from sim_host.rotation import Vec, cross


class Controller(Protocol):
    def update(self, state: BaseState, target: Target, applied: Applied, dt_s: float) -> Command:
        """The wrench for this tick; `applied` is what the rotors produced on the previous one."""
        ...

    def reset(self) -> None:
        """Forget everything remembered (integrators, observers): the motors stopped."""
        ...


class Geometric:
    """The seed's geometric controller on SE(3), its memory carried between ticks."""

    def __init__(self, mass_kg: float, inertia_kgm2: Vec, gains: Gains) -> None:
        self.constants = law_constants(mass_kg, inertia_kgm2, gains)
        self.memory = ControllerState()

    def update(self, state: BaseState, target: Target, applied: Applied, dt_s: float) -> Command:
        command, self.memory = control_with(state, target, self.memory, applied, self.constants, dt_s)
        return command

    def reset(self) -> None:
        self.memory = ControllerState()


@dataclass(frozen=True, slots=True)
class PidGains:
    """PX4's multicopter cascade (mc_pos_control, mc_att_control, mc_rate_control), its gains per
    unit mass and inertia: PX4 scales its outputs to normalised thrust and actuator commands, here
    they are accelerations, so they carry across vehicles as the geometric gains do."""

    position_per_s: Vec = field(default_factory=lambda: np.array([1.8, 1.8, 2.0]))  # MPC_XY_P, MPC_Z_P
    velocity_per_s: Vec = field(default_factory=lambda: np.array([4.0, 4.0, 6.0]))  # MPC_*_VEL_P_ACC
    velocity_integral_per_s2: Vec = field(default_factory=lambda: np.array([0.4, 0.4, 2.0]))  # ..._I_ACC
    velocity_derivative: Vec = field(default_factory=lambda: np.array([0.2, 0.2, 0.0]))  # ..._D_ACC
    max_velocity_mps: Vec = field(default_factory=lambda: np.array([12.0, 12.0, 3.0]))  # MPC_*_VEL_MAX
    attitude_per_s: Vec = field(default_factory=lambda: np.array([8.0, 8.0, 3.0]))  # MC_ROLL_P, ...
    max_rate_rad_s: Vec = field(default_factory=lambda: np.array([3.8, 3.8, 3.5]))  # MC_*RATE_MAX
    rate_per_s: Vec = field(default_factory=lambda: np.array([40.0, 40.0, 20.0]))  # MC_*RATE_P
    rate_integral_per_s2: Vec = field(default_factory=lambda: np.array([60.0, 60.0, 20.0]))  # MC_*RATE_I
    max_rate_integral_per_s2: float = 30.0  # MC_RR_INT_LIM, per unit inertia
    max_tilt_rad: float = 0.7  # MPC_TILTMAX_AIR
    min_thrust_per_weight: float = 0.1  # MPC_THR_MIN


@dataclass(frozen=True, slots=True)
class PidMemory:
    velocity_integral_mps2: Vec = field(default_factory=lambda: np.zeros(3))
    previous_velocity_enu_mps: Vec | None = None
    rate_integral_per_s2: Vec = field(default_factory=lambda: np.zeros(3))


def cascaded_pid(
    state: BaseState, target: Target, memory: PidMemory, mass_kg: float, inertia_kgm2: Vec, gains: PidGains,
    dt_s: float,
) -> tuple[Command, PidMemory]:  # fmt: skip
    """One tick of the cascade. Pure: the memory in, the next one out."""
    velocity = state.velocity_enu_mps
    velocity_sp = target.velocity_enu_mps + gains.position_per_s * (
        target.position_enu_m - state.position_enu_m
    )
    velocity_sp = np.clip(velocity_sp, -gains.max_velocity_mps, gains.max_velocity_mps)
    error = velocity_sp - velocity
    previous = velocity if memory.previous_velocity_enu_mps is None else memory.previous_velocity_enu_mps
    damping = gains.velocity_derivative * (velocity - previous) / dt_s  # on the measurement, as PX4
    integral = memory.velocity_integral_mps2 + gains.velocity_integral_per_s2 * error * dt_s
    acceleration = target.acceleration_enu_mps2 + gains.velocity_per_s * error + integral - damping
    weight = mass_kg * GRAVITY_MPS2
    force = limit_tilt(
        mass_kg * (acceleration + np.array([0.0, 0.0, GRAVITY_MPS2])),
        gains.max_tilt_rad,
        gains.min_thrust_per_weight * weight,
    )
    rotation, rotation_d = state.rotation_matrix(), desired_rotation(force, target.yaw_rad)
    thrust_n = max(float(force @ rotation[:, 2]), 0.0)  # the desired force on the body's z, as PX4
    relative = rotation_d.T @ rotation
    attitude_error = 0.5 * np.array(
        [relative[2, 1] - relative[1, 2], relative[0, 2] - relative[2, 0], relative[1, 0] - relative[0, 1]]
    )
    rate_sp = np.clip(-gains.attitude_per_s * attitude_error, -gains.max_rate_rad_s, gains.max_rate_rad_s)
    omega = state.angular_velocity_flu_rps
    rate_error = rate_sp - omega
    limit = gains.max_rate_integral_per_s2
    rate_integral = np.clip(
        memory.rate_integral_per_s2 + gains.rate_integral_per_s2 * rate_error * dt_s, -limit, limit
    )
    angular_acceleration = gains.rate_per_s * rate_error + rate_integral
    torque = inertia_kgm2 * angular_acceleration + cross(omega, inertia_kgm2 * omega)
    return Command(thrust_n, torque, rotation_d), PidMemory(integral, velocity.copy(), rate_integral)


class CascadedPid:
    """PX4's cascade, its memory carried between ticks."""

    def __init__(self, mass_kg: float, inertia_kgm2: Vec, gains: PidGains | None = None) -> None:
        self.mass_kg, self.inertia_kgm2 = mass_kg, inertia_kgm2
        self.gains = gains or PidGains()
        self.memory = PidMemory()

    def update(self, state: BaseState, target: Target, applied: Applied, dt_s: float) -> Command:
        command, self.memory = cascaded_pid(
            state, target, self.memory, self.mass_kg, self.inertia_kgm2, self.gains, dt_s
        )
        return command

    def reset(self) -> None:
        self.memory = PidMemory()


# name → the controller for a vehicle of (mass kg, inertia diagonal kg m²) with the sim's gains
CONTROLLERS: dict[str, Callable[[float, Vec, Gains], Controller]] = {
    "geometric": Geometric,
    "cascaded-pid": lambda mass_kg, inertia_kgm2, _: CascadedPid(mass_kg, inertia_kgm2),
}
DEFAULT_CONTROLLER = "geometric"
