"""The PyBullet world: the robot from its URDF, the scenery from the world file, stepped at a fixed rate.

Everything here is I/O with the physics engine; the control laws live in pure modules.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pybullet

from sim_host.compiled import kernel, matvec3, tmatvec3
from sim_host.control import GRAVITY_MPS2, BaseState
from sim_host.rigid import base_link_inertia_kgm2, fold_fixed_links
from sim_host.rotation import Vec, cross, matrix_from_quaternion, norm, quaternion_product, yaw_of
from sim_host.vehicle import (
    ARM_JOINTS,
    FINGER_JOINTS,
    FINGER_LINKS,
    FINGER_MAX_FORCE_N,
    FINGER_OPEN_M,
    FINGER_PAD_OFFSET_M,
    GRIPPER_LINK,
)
from sim_host.world import Body, World

Triple = tuple[float, float, float]
# Sweeps of Bullet's constraint solver a step (its default: 50). Ten hold the payload in the fingers
# and the vehicle on its legs as well: the pick and place's figures move by < 0.5 %, and a step with
# contacts costs three quarters as much (flying, the solver has nothing to sweep).
SOLVER_ITERATIONS = 10


# PhysicsWorld.readings(), what a tick reads after the step, in one array: the base link origin's
# position (world ENU, m) and velocity (m/s), orientation [x, y, z, w], body rates (FLU, rad/s) and
# rotation matrix (row-major); the arm joints' angles (rad) and rates (rad/s); the fingers' positions
# (m); and, for the safety rules and the land detector, the heading (rad), the horizontal speed (m/s)
# and the rotation rate (rad/s).
POSITION, VELOCITY, ORIENTATION, RATES, ROTATION = (
    slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13), slice(13, 22)
)  # fmt: skip
ARM_ANGLES, ARM_RATES, FINGERS = slice(22, 25), slice(25, 28), slice(28, 30)
YAW, HORIZONTAL_SPEED, ROTATION_RATE = 30, 31, 32


def default_urdf() -> Path:
    return Path(str(resources.files("sim_host") / "model" / "aerial_manipulator.urdf"))


@dataclass(frozen=True, slots=True)
class JointReadings:
    arm_positions_rad: Vec
    arm_velocities_rps: Vec
    gripper_opening_m: float
    finger_positions_m: tuple[float, float]


@dataclass(frozen=True, slots=True)
class ObjectState:
    name: str
    position_enu_m: Vec
    orientation_xyzw: Vec
    grasped: bool


def _rgba(body: Body) -> list[float]:
    return [c / 255 for c in body.color_rgb] + [1.0]


def _load_folded(urdf_path: Path, start_position_enu_m: Vec, client: int) -> int:
    """The robot, its fixed links folded into the base (sim_host/rigid.py: the same rigid body with
    eight links fewer, about half of PyBullet's step)."""
    with tempfile.TemporaryDirectory(prefix="aerial-avatar-urdf-") as folder:
        folded = Path(folder) / urdf_path.name
        folded.write_text(fold_fixed_links(urdf_path.read_text(encoding="utf-8"), urdf_path.parent))
        handle: int = pybullet.loadURDF(
            str(folded),
            basePosition=start_position_enu_m.tolist(),
            flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=client,
        )
    return handle


class PhysicsWorld:
    """Owns one PyBullet client in DIRECT mode (no display)."""

    def __init__(
        self, urdf_path: Path, world: World, physics_rate_hz: float, start_position_enu_m: Vec
    ) -> None:
        self.dt_s = 1.0 / physics_rate_hz
        self.sim_time_s = 0.0
        self._client = client = pybullet.connect(pybullet.DIRECT)
        pybullet.setGravity(0.0, 0.0, -GRAVITY_MPS2, physicsClientId=client)
        pybullet.setTimeStep(self.dt_s, physicsClientId=client)
        pybullet.setPhysicsEngineParameter(numSolverIterations=SOLVER_ITERATIONS, physicsClientId=client)
        plane = pybullet.createCollisionShape(pybullet.GEOM_PLANE, physicsClientId=client)
        self._ground = pybullet.createMultiBody(0.0, plane, physicsClientId=client)
        self.robot = _load_folded(urdf_path, start_position_enu_m, client)
        self._links = self._index_links()
        self._arm = [self._links[name] for name in ARM_JOINTS]
        self._fingers = [self._links[name] for name in FINGER_JOINTS]
        self._arm_and_fingers = self._arm + self._fingers
        self._finger_links = [self._links[name] for name in FINGER_LINKS]
        self._gripper = self._links[GRIPPER_LINK]
        self.mass_kg = self._total_mass_kg()
        base = pybullet.getDynamicsInfo(self.robot, -1, physicsClientId=client)
        # The base link's own inertia (its folded links' apart), diagonal, as the controller models it.
        self.base_inertia_kgm2 = base_link_inertia_kgm2(urdf_path.read_text(encoding="utf-8"))
        self.com_offset_m = np.array(base[3])  # base link origin → the base body's centre of mass, FLU
        # PyBullet reports the base's pose as its principal axes' frame: this turns that back into
        # the link's (a rotation of 0.25° here: the folded legs give the body a product of inertia).
        x, y, z, w = base[4]
        self._principal_to_link_xyzw = np.array([-x, -y, -z, w])
        self.arm_limits_rad = self._limits(self._arm)
        # Torque control of the arm needs PyBullet's default velocity motors switched off.
        pybullet.setJointMotorControlArray(
            self.robot, self._arm, pybullet.VELOCITY_CONTROL, forces=[0.0] * 3, physicsClientId=client
        )
        self.world = world
        self._objects: dict[str, int] = {}
        for body in world.bodies:
            self._objects[body.name] = self._create_body(body)
        self._graspable = {n: i for n, i in self._objects.items() if world.body(n).graspable}
        self._grasp: tuple[str, int] | None = None
        self._gripper_closed: bool | None = None

    def _index_links(self) -> dict[str, int]:
        """Joint names and child-link names → the link index PyBullet uses for both."""
        index: dict[str, int] = {}
        for i in range(pybullet.getNumJoints(self.robot, physicsClientId=self._client)):
            info = pybullet.getJointInfo(self.robot, i, physicsClientId=self._client)
            index[info[1].decode()] = i
            index[info[12].decode()] = i
        return index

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

    def reset_arm(self, positions_rad: Vec) -> None:
        """Put the arm joints at these angles, at rest (before the first step)."""
        for index, angle in zip(self._arm, positions_rad.tolist(), strict=True):
            pybullet.resetJointState(self.robot, index, angle, 0.0, physicsClientId=self._client)

    def arm_clearance_m(self) -> float:
        """How far the lowest arm or finger link is above the ground plane (negative: in it)."""
        reach_m = 1.0
        distances = [
            point[8]
            for index in (*self._arm, *self._fingers)
            for point in pybullet.getClosestPoints(
                self.robot, self._ground, reach_m, linkIndexA=index, physicsClientId=self._client
            )
        ]
        return float(min(distances, default=reach_m))

    def _create_body(self, body: Body) -> int:
        client = self._client
        sx, sy, sz = body.size_m
        if body.shape == "box":
            half = [sx / 2, sy / 2, sz / 2]
            collision = pybullet.createCollisionShape(
                pybullet.GEOM_BOX, halfExtents=half, physicsClientId=client
            )
            visual = pybullet.createVisualShape(
                pybullet.GEOM_BOX, halfExtents=half, rgbaColor=_rgba(body), physicsClientId=client
            )
        else:
            collision = pybullet.createCollisionShape(
                pybullet.GEOM_CYLINDER, radius=sx / 2, height=sz, physicsClientId=client
            )
            visual = pybullet.createVisualShape(
                pybullet.GEOM_CYLINDER,
                radius=sx / 2,
                length=sz,
                rgbaColor=_rgba(body),
                physicsClientId=client,
            )
        orientation = pybullet.getQuaternionFromEuler([0.0, 0.0, body.yaw_rad])
        handle: int = pybullet.createMultiBody(
            body.mass_kg, collision, visual, list(body.position_enu_m), orientation, physicsClientId=client
        )
        if body.movable:
            # At rest (on the table) it sleeps, as Bullet lets bodies do: its contacts are not solved
            # every tick (≈ 8 µs of a 40 µs step) until something touches it and wakes it.
            pybullet.changeDynamics(
                handle,
                -1,
                lateralFriction=1.0,
                activationState=pybullet.ACTIVATION_STATE_ENABLE_SLEEPING,
                physicsClientId=client,
            )
        return handle

    def base_state(self) -> BaseState:
        """Pose and velocity of the base link origin (the URDF frame, not the centre of mass)."""
        return base_state_of(self.readings())

    def readings(self) -> Vec:
        """What a tick reads, in one array (POSITION .. ROTATION_RATE above); sim_host/tick.py reads
        it, base_state_of() and joints_of() make the state and the joints of it."""
        robot, client = self.robot, self._client
        com, orientation = pybullet.getBasePositionAndOrientation(robot, physicsClientId=client)
        velocity, angular_world = pybullet.getBaseVelocity(robot, physicsClientId=client)
        *arm, left, right = pybullet.getJointStates(robot, self._arm_and_fingers, physicsClientId=client)
        angles, rates = [joint[0] for joint in arm], [joint[1] for joint in arm]
        raw = np.array([*com, *orientation, *velocity, *angular_world, *angles, *rates, left[0], right[0]])
        return _base_from_com(raw, self._principal_to_link_xyzw, self.com_offset_m)

    def actuate(self, wrench: Vec, arm_torques_nm: Vec) -> None:
        """The rotors' resultant (sim_host/drive.py: the centre of mass, the force and the torque
        about it, world frame, in one array) as one force and one torque, cleared each step; and
        the arm's joint torques."""
        robot, client, world = self.robot, self._client, pybullet.WORLD_FRAME
        values = wrench.tolist()
        com, force, torque = values[0:3], values[3:6], values[6:9]
        pybullet.applyExternalForce(robot, -1, force, com, world, physicsClientId=client)
        pybullet.applyExternalTorque(robot, -1, torque, world, physicsClientId=client)
        torque_control, forces = pybullet.TORQUE_CONTROL, arm_torques_nm.tolist()
        pybullet.setJointMotorControlArray(
            robot, self._arm, torque_control, forces=forces, physicsClientId=client
        )

    def command_gripper(self, closed: bool) -> None:
        """Close or open the fingers (PyBullet keeps a motor's target until it is changed); while
        closed and holding nothing, grasp what both fingers touch."""
        if closed != self._gripper_closed:
            pybullet.setJointMotorControlArray(
                self.robot,
                self._fingers,
                pybullet.POSITION_CONTROL,
                targetPositions=[0.0 if closed else FINGER_OPEN_M] * 2,
                forces=[FINGER_MAX_FORCE_N] * 2,
                physicsClientId=self._client,
            )
            self._gripper_closed = closed
        if not closed and self._grasp is not None:
            pybullet.removeConstraint(self._grasp[1], physicsClientId=self._client)
            self._grasp = None
        if closed and self._grasp is None:
            self._try_grasp()

    def _touches(self, link: int, handle: int) -> bool:
        return bool(pybullet.getContactPoints(self.robot, handle, link, -1, physicsClientId=self._client))

    def _try_grasp(self) -> None:
        """Attach an object only when both fingers are in contact with it (it is enclosed)."""
        for name, handle in self._graspable.items():
            if all(self._touches(link, handle) for link in self._finger_links):
                client = self._client
                gripper = pybullet.getLinkState(self.robot, self._gripper, physicsClientId=client)
                obj_pos, obj_orn = pybullet.getBasePositionAndOrientation(handle, physicsClientId=client)
                inverse_pos, inverse_orn = pybullet.invertTransform(gripper[0], gripper[1])  # COM frame
                local_pos, local_orn = pybullet.multiplyTransforms(inverse_pos, inverse_orn, obj_pos, obj_orn)
                constraint = pybullet.createConstraint(
                    self.robot,
                    self._gripper,
                    handle,
                    -1,
                    pybullet.JOINT_FIXED,
                    [0, 0, 0],
                    local_pos,
                    [0, 0, 0],
                    local_orn,
                    physicsClientId=client,
                )
                pybullet.changeConstraint(constraint, maxForce=50.0, physicsClientId=client)
                self._grasp = (name, constraint)
                return

    @property
    def grasped(self) -> str | None:
        return self._grasp[0] if self._grasp is not None else None

    def objects(self) -> list[ObjectState]:
        states = []
        for name, handle in self._objects.items():
            if not self.world.body(name).movable:
                continue
            position, orientation = pybullet.getBasePositionAndOrientation(
                handle, physicsClientId=self._client
            )
            states.append(ObjectState(name, np.array(position), np.array(orientation), name == self.grasped))
        return states

    def step(self) -> None:
        pybullet.stepSimulation(physicsClientId=self._client)
        self.sim_time_s += self.dt_s

    def close(self) -> None:
        pybullet.disconnect(physicsClientId=self._client)


def base_state_of(readings: Vec) -> BaseState:
    """The BaseState in PhysicsWorld.readings()' array (its parts are views of it)."""
    rotation = readings[ROTATION].reshape(3, 3)
    return BaseState(readings[POSITION], readings[VELOCITY], readings[ORIENTATION], readings[RATES], rotation)


def joints_of(readings: Vec) -> JointReadings:
    """The JointReadings in PhysicsWorld.readings()' array."""
    left, right = readings[FINGERS].tolist()
    opening_m = float(readings[FINGERS.start] + readings[FINGERS.start + 1]) + FINGER_PAD_OFFSET_M
    return JointReadings(readings[ARM_ANGLES], readings[ARM_RATES], opening_m, (left, right))


@kernel
def _base_from_com(raw: Vec, principal_to_link_xyzw: Vec, com_offset_m: Vec) -> Vec:
    """PyBullet's readings (the base's centre of mass position, its principal axes' orientation, the
    velocity and world rates, then the joints') → PhysicsWorld.readings()."""
    com, velocity, omega_world = raw[:3], raw[7:10], raw[10:13]
    q_xyzw = quaternion_product(raw[3:7], principal_to_link_xyzw)
    rotation = matrix_from_quaternion(q_xyzw)
    lever = matvec3(rotation, com_offset_m)
    velocity_origin = velocity - cross(omega_world, lever)
    rates = tmatvec3(rotation, omega_world)
    motion = np.array([yaw_of(q_xyzw), math.hypot(velocity_origin[0], velocity_origin[1]), norm(rates)])
    return np.concatenate((com - lever, velocity_origin, q_xyzw, rates, rotation.ravel(), raw[13:], motion))
