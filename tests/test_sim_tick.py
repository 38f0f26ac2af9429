"""sim_host/tick.py: the tick's maths in one compiled call gives what its parts give called one by one."""

from __future__ import annotations

import numpy as np
import pytest

from sim_host import arm, tick
from sim_host.control import (
    Applied,
    BaseState,
    ControllerState,
    Gains,
    Target,
    control,
    law_constants,
    target_array,
)
from sim_host.drive import Drive
from sim_host.rotation import matrix_from_quaternion
from sim_host.vehicle import Airframe

DT_S = 0.001
MASS_KG, INERTIA = 2.6, np.array([0.011, 0.015, 0.021])
AIRFRAME = Airframe()
DRIVE = Drive.for_airframe(AIRFRAME, np.array([0.01, -0.02, -0.05]), DT_S)
ARM_GAINS = arm.ArmGains()
LAYOUT = tick.Layout.of(len(AIRFRAME.rotors))


def readings(state: BaseState, arm_angles_rad: np.ndarray, arm_rates_rad_s: np.ndarray) -> np.ndarray:
    """PhysicsWorld.readings()' layout, filled from a state."""
    return np.concatenate(
        (
            state.position_enu_m,
            state.velocity_enu_mps,
            state.orientation_xyzw,
            state.angular_velocity_flu_rps,
            state.rotation_matrix().ravel(),
            arm_angles_rad,
            arm_rates_rad_s,
        )
    )


def flown(
    memory: np.ndarray, state: BaseState, target: Target, goal_rad: np.ndarray, motors_on: bool
) -> np.ndarray:
    angles, rates = np.array([0.1, -0.4, 0.2]), np.array([0.3, 0.0, -0.1])
    return tick.flight_maths(
        memory, readings(state, angles, rates), target_array(target), target.yaw_rad, np.zeros(4), motors_on,
        True, goal_rad, law_constants(MASS_KG, INERTIA, Gains()), DRIVE.inverse, DRIVE.allocation_matrix,
        DRIVE.rotor, DRIVE.com_offset_m, tick.arm_constants(ARM_GAINS), DT_S,
    )  # fmt: skip


@pytest.mark.parametrize("motors_on", [True, False], ids=["flying", "motors off"])
def test_the_tick_chains_the_law_the_drive_and_the_arm_as_the_parts_do(motors_on: bool) -> None:
    """Two ticks through flight_maths against control(), Drive.tick and arm.tick called one by one,
    each fed what the other gave: the same numbers to the last bit, the law's memory carried over."""
    q = np.array([0.1, -0.05, 0.2, 0.97]) / np.linalg.norm([0.1, -0.05, 0.2, 0.97])
    state = BaseState(np.array([1.0, 2.0, 3.0]), np.array([0.2, -0.1, 0.05]), q, np.array([0.1, 0.2, -0.3]))
    target = Target(np.array([1.5, 2.0, 3.2]), np.array([0.1, 0.0, 0.0]), 0.4, np.array([0.0, 0.2, 0.0]))
    goal_rad = np.array([0.5, -0.3, 1.0])
    memory = LAYOUT.initial(np.array([0.0, -1.2, 0.0]))
    previous, applied = ControllerState(), Applied(np.zeros(3), np.zeros(3))
    desired, speeds, arm_target = np.zeros(6), np.zeros(6), np.array([0.0, -1.2, 0.0])
    for _ in range(2):
        memory = flown(memory, state, target, goal_rad, motors_on)
        wrench = None
        if motors_on:
            command, previous = control(state, target, previous, applied, MASS_KG, INERTIA, Gains(), DT_S)
            wrench = (command.thrust_n, command.torque_flu_nm)
            np.testing.assert_array_equal(memory[tick.CONTROLLER], previous.memory)
        driven = DRIVE.tick(wrench, desired, speeds, state.position_enu_m, state.rotation_matrix())
        desired, speeds = driven.desired_speeds_rad_s, driven.speeds_rad_s
        applied = Applied(driven.force_enu_n, driven.torque_flu_nm)
        arm_target, torques = arm.tick(
            np.array([0.1, -0.4, 0.2]), np.array([0.3, 0.0, -0.1]), arm_target, goal_rad, ARM_GAINS, DT_S
        )
        parts = [
            (LAYOUT.desired_speeds, desired),
            (LAYOUT.speeds, speeds),
            (LAYOUT.thrusts, driven.thrusts_n),
            (LAYOUT.com, driven.com_enu_m),
            (LAYOUT.force, driven.force_enu_n),
            (LAYOUT.torque_com, driven.torque_com_enu_nm),
            (LAYOUT.torque_flu, driven.torque_flu_nm),
            (tick.ARM_TARGET, arm_target),
            (tick.ARM_TORQUE, torques),
        ]
        for part, expected in parts:
            np.testing.assert_array_equal(memory[part], expected)
        assert memory[tick.THRUST_COMMAND] == (wrench[0] if wrench is not None else 0.0)
        assert memory[tick.FRESH] == (0.0 if motors_on else 1.0)
    assert np.any(speeds > 0.0) == motors_on


def test_the_layout_covers_the_memory_once() -> None:
    """Every number of the memory belongs to exactly one named part."""
    parts = [
        tick.CONTROLLER,
        slice(tick.FRESH, tick.FRESH + 1),
        slice(tick.THRUST_COMMAND, tick.THRUST_COMMAND + 1),
    ]
    parts += [tick.ARM_TARGET, tick.ARM_TORQUE, LAYOUT.desired_speeds, LAYOUT.speeds, LAYOUT.thrusts]
    parts += [LAYOUT.com, LAYOUT.force, LAYOUT.torque_com, LAYOUT.torque_flu]
    assert LAYOUT.wrench == slice(LAYOUT.com.start, LAYOUT.torque_com.stop)
    owners = np.zeros(LAYOUT.size, int)
    for part in parts:
        owners[part] += 1
    assert owners.tolist() == [1] * LAYOUT.size
    assert LAYOUT.size == tick.DRIVEN + 3 * 6 + tick.WRENCH


def test_a_rotation_matrix_in_the_readings_is_the_orientations() -> None:
    q = np.array([0.0, 0.0, np.sin(0.3), np.cos(0.3)])
    state = BaseState(np.zeros(3), np.zeros(3), q, np.zeros(3))
    packed = readings(state, np.zeros(3), np.zeros(3))
    np.testing.assert_array_equal(packed[13:22].reshape(3, 3), matrix_from_quaternion(q))
