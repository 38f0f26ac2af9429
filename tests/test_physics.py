"""The PyBullet world with the shipped robot model."""

from __future__ import annotations

import numpy as np
import pytest

from sim_host.control import Gains, Target, control_wrench
from sim_host.physics import PhysicsWorld, default_urdf


@pytest.fixture
def world() -> PhysicsWorld:
    return PhysicsWorld(default_urdf(), 1000.0, np.array([0.0, 0.0, 0.3]))


def test_model_mass_and_inertia_match_the_reference_airframe(world: PhysicsWorld) -> None:
    assert 2.5 <= world.mass_kg <= 2.8
    assert np.allclose(world.base_inertia_kgm2, [0.011, 0.015, 0.021])
    assert world.arm_limits_rad[1] == pytest.approx((-0.785, 0.785))
    assert world.arm_limits_rad[2] == pytest.approx((-1.05, 2.09))


def test_unpowered_vehicle_settles_level_on_its_legs(world: PhysicsWorld) -> None:
    for _ in range(1500):
        world.command_arm(np.zeros(3), False)
        world.step()
    state = world.base_state()
    assert 0.18 < state.position_enu_m[2] < 0.23
    assert abs(state.orientation_xyzw[3]) > 0.999
    assert np.linalg.norm(state.velocity_enu_mps) < 0.01


def test_controller_flies_to_a_setpoint_while_the_arm_moves(world: PhysicsWorld) -> None:
    target = Target(np.array([1.0, -0.5, 1.5]), np.zeros(3), 0.4)
    for _ in range(6000):
        world.apply_wrench(
            control_wrench(world.base_state(), target, world.mass_kg, world.base_inertia_kgm2, Gains())
        )
        world.command_arm(np.array([0.5, 0.3, 0.5]), True)
        world.step()
    state = world.base_state()
    assert np.linalg.norm(state.position_enu_m - target.position_enu_m) < 0.02
    joints = world.joints()
    assert np.allclose(joints.arm_positions_rad, [0.5, 0.3, 0.5], atol=0.01)
    assert joints.gripper_opening_m == pytest.approx(0.01, abs=0.003)


def test_joint_targets_beyond_the_limits_are_clamped(world: PhysicsWorld) -> None:
    for _ in range(2000):
        world.command_arm(np.array([0.0, 3.0, -3.0]), False)
        world.step()
    joints = world.joints()
    assert joints.arm_positions_rad[1] == pytest.approx(0.785, abs=0.02)
    assert joints.arm_positions_rad[2] == pytest.approx(-1.05, abs=0.02)
