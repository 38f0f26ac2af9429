"""The PyBullet world: the robot from its URDF on a ground plane, stepped at a fixed rate."""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pybullet

from sim_host.control import BaseState, Wrench
from sim_host.rotation import Vec, matrix_from_quaternion

ARM_JOINTS = ("arm_yaw", "arm_pitch", "wrist")
FINGER_JOINTS = ("finger_left", "finger_right")
FINGER_OPEN_M = 0.035
FINGER_PAD_OFFSET_M = 0.01  # opening between the pads when both finger joints are at 0
ARM_POSITION_GAIN = 0.3  # PyBullet's PD motor gains, dimensionless (per-step position/velocity)
ARM_VELOCITY_GAIN = 1.0
ARM_MAX_TORQUE_NM = 2.0
FINGER_MAX_FORCE_N = 10.0
GROUND_COLLISION_GROUP = 0b10
_GRAVITY_MPS2 = 9.81


def default_urdf() -> Path:
    return Path(str(resources.files("sim_host") / "model" / "aerial_manipulator.urdf"))


@dataclass(frozen=True, slots=True)
class JointReadings:
    arm_positions_rad: Vec
    arm_velocities_rps: Vec
    gripper_opening_m: float


class PhysicsWorld:
    """Owns one PyBullet client in DIRECT mode (no display)."""

    def __init__(self, urdf_path: Path, physics_rate_hz: float, start_position_enu_m: Vec) -> None:
        self.dt_s = 1.0 / physics_rate_hz
        self.sim_time_s = 0.0
        self._client = pybullet.connect(pybullet.DIRECT)
        pybullet.setGravity(0.0, 0.0, -_GRAVITY_MPS2, physicsClientId=self._client)
        pybullet.setTimeStep(self.dt_s, physicsClientId=self._client)
        plane = pybullet.createCollisionShape(pybullet.GEOM_PLANE, physicsClientId=self._client)
        self._ground = pybullet.createMultiBody(0.0, plane, physicsClientId=self._client)
        self.robot = pybullet.loadURDF(
            str(urdf_path),
            basePosition=start_position_enu_m.tolist(),
            flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=self._client,
        )
        self._joint_index = self._index_joints()
        self._arm = [self._joint_index[name] for name in ARM_JOINTS]
        self._fingers = [self._joint_index[name] for name in FINGER_JOINTS]
        self.mass_kg = self._total_mass_kg()
        self.base_inertia_kgm2 = np.array(
            pybullet.getDynamicsInfo(self.robot, -1, physicsClientId=self._client)[2]
        )
        self.arm_limits_rad = self._limits(self._arm)
        self._keep_arm_off_the_ground()

    def _index_joints(self) -> dict[str, int]:
        count = pybullet.getNumJoints(self.robot, physicsClientId=self._client)
        return {
            pybullet.getJointInfo(self.robot, index, physicsClientId=self._client)[1].decode(): index
            for index in range(count)
        }

    def _total_mass_kg(self) -> float:
        links = range(-1, pybullet.getNumJoints(self.robot, physicsClientId=self._client))
        return float(
            sum(pybullet.getDynamicsInfo(self.robot, i, physicsClientId=self._client)[0] for i in links)
        )

    def _limits(self, joints: list[int]) -> list[tuple[float, float]]:
        limits = []
        for index in joints:
            info = pybullet.getJointInfo(self.robot, index, physicsClientId=self._client)
            low, high = float(info[8]), float(info[9])
            limits.append((low, high) if low < high else (-np.inf, np.inf))
        return limits

    def _keep_arm_off_the_ground(self) -> None:
        # The arm hangs below the landing feet; on the ground it would tip the vehicle over.
        # Until takeoff poses are planned, arm links do not collide with the ground plane.
        for index in (*self._arm, *self._fingers):
            pybullet.setCollisionFilterPair(
                self.robot, self._ground, index, -1, 0, physicsClientId=self._client
            )

    def base_state(self) -> BaseState:
        position, orientation = pybullet.getBasePositionAndOrientation(
            self.robot, physicsClientId=self._client
        )
        velocity, angular_world = pybullet.getBaseVelocity(self.robot, physicsClientId=self._client)
        q_xyzw = np.array(orientation)
        rotation = matrix_from_quaternion(q_xyzw)
        return BaseState(np.array(position), np.array(velocity), q_xyzw, rotation.T @ np.array(angular_world))

    def joints(self) -> JointReadings:
        arm = pybullet.getJointStates(self.robot, self._arm, physicsClientId=self._client)
        fingers = pybullet.getJointStates(self.robot, self._fingers, physicsClientId=self._client)
        return JointReadings(
            np.array([s[0] for s in arm]),
            np.array([s[1] for s in arm]),
            float(sum(s[0] for s in fingers)) + FINGER_PAD_OFFSET_M,
        )

    def apply_wrench(self, wrench: Wrench) -> None:
        """World-frame force at the base centre of mass and torque; cleared after each step."""
        position, _ = pybullet.getBasePositionAndOrientation(self.robot, physicsClientId=self._client)
        pybullet.applyExternalForce(
            self.robot,
            -1,
            wrench.force_enu_n.tolist(),
            position,
            pybullet.WORLD_FRAME,
            physicsClientId=self._client,
        )
        pybullet.applyExternalTorque(
            self.robot,
            -1,
            wrench.torque_enu_nm.tolist(),
            pybullet.WORLD_FRAME,
            physicsClientId=self._client,
        )

    def command_arm(self, joint_targets_rad: Vec, gripper_closed: bool) -> None:
        """PD position control of each joint toward its (limit-clamped) target."""
        targets = [
            float(np.clip(q, low, high))
            for q, (low, high) in zip(joint_targets_rad, self.arm_limits_rad, strict=True)
        ]
        pybullet.setJointMotorControlArray(
            self.robot,
            self._arm,
            pybullet.POSITION_CONTROL,
            targetPositions=targets,
            positionGains=[ARM_POSITION_GAIN] * 3,
            velocityGains=[ARM_VELOCITY_GAIN] * 3,
            forces=[ARM_MAX_TORQUE_NM] * 3,
            physicsClientId=self._client,
        )
        finger = 0.0 if gripper_closed else FINGER_OPEN_M
        pybullet.setJointMotorControlArray(
            self.robot,
            self._fingers,
            pybullet.POSITION_CONTROL,
            targetPositions=[finger] * 2,
            forces=[FINGER_MAX_FORCE_N] * 2,
            physicsClientId=self._client,
        )

    def step(self) -> None:
        pybullet.stepSimulation(physicsClientId=self._client)
        self.sim_time_s += self.dt_s

    def close(self) -> None:
        pybullet.disconnect(physicsClientId=self._client)
