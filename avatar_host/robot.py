"""The robot drawn from the URDF the sim serves, animated from vehicle/pose and arm/joints."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import rerun as rr
import rerun.urdf as rru

from avatar_host.columns import Columns
from schemas import ArmJoints, Header, VehiclePose
from schemas.vehicle_limits import ARM_JOINTS, FINGER_JOINTS

ROBOT_PREFIX = "robot"
BASE_ENTITY = "world/vehicle"  # holds the world → base_link transform
# Holds every moving joint's parent → child link transform, a row per joint: the frames place them,
# and one entity makes one chunk per flush instead of one per joint.
JOINTS_ENTITY = f"{ROBOT_PREFIX}/joints"
WORLD_FRAME = "tf#/world"  # the implicit frame of the "world" entity, where the scenery lives


def _quaternion_multiply(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    """a ⊗ b, both [x, y, z, w]."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def _axis_angle(axis: tuple[float, ...], angle_rad: float) -> tuple[float, ...]:
    half = angle_rad / 2
    return (axis[0] * math.sin(half), axis[1] * math.sin(half), axis[2] * math.sin(half), math.cos(half))


def _rotate(q: tuple[float, ...], v: tuple[float, ...]) -> tuple[float, ...]:
    x, y, z, _ = _quaternion_multiply(_quaternion_multiply(q, (*v, 0.0)), (-q[0], -q[1], -q[2], q[3]))
    return (x, y, z)


def joint_pose(joint: rru.UrdfJoint, value: float) -> tuple[float, ...]:
    """Parent → child link transform of a URDF joint at `value` (rad or m): translation then
    quaternion [x, y, z, w], as `joint.compute_transform` gives it (origin, then the motion)."""
    roll, pitch, yaw = joint.origin_rpy
    origin = _quaternion_multiply(
        _quaternion_multiply(_axis_angle((0.0, 0.0, 1.0), yaw), _axis_angle((0.0, 1.0, 0.0), pitch)),
        _axis_angle((1.0, 0.0, 0.0), roll),
    )
    translation = tuple(joint.origin_xyz)
    if joint.joint_type == "prismatic":
        moved = _rotate(origin, tuple(a * value for a in joint.axis))
        return (*(t + m for t, m in zip(translation, moved, strict=True)), *origin)
    if joint.joint_type in ("revolute", "continuous"):
        return (*translation, *_quaternion_multiply(origin, _axis_angle(joint.axis, value)))
    return (*translation, *origin)


def batch_base(columns: Columns, header: Header, pose: VehiclePose, root_frame: str, now_ns: int) -> None:
    """The world → robot base transform, as a row of the batched columns."""
    columns.transform(
        BASE_ENTITY,
        VehiclePose.KEY,
        header.stamp_ns,
        header.seq,
        (*pose.position_enu_m, *pose.orientation_xyzw),
        now_ns,
        (WORLD_FRAME, root_frame),
    )


class RobotView:
    """Logs the URDF once (static) and one transform per moving joint per arm/joints message."""

    def __init__(self, rec: rr.RecordingStream, urdf_xml: str, robot_name: str) -> None:
        self._rec = rec
        self._folder = tempfile.TemporaryDirectory(prefix="avatar-urdf-")
        path = Path(self._folder.name) / f"{robot_name or 'robot'}.urdf"
        path.write_text(urdf_xml, encoding="utf-8")
        self.tree = rru.UrdfTree.from_file_path(path, entity_path_prefix=ROBOT_PREFIX)
        rec.log_file_from_path(path, entity_path_prefix=ROBOT_PREFIX, static=True)
        self.root_frame = self.tree.root_link().name
        self.link_names = [joint.child_link for joint in self.tree.joints()] + [self.root_frame]
        self._fingers_logged: tuple[float, ...] | None = None
        self._joints = {
            name: joint
            for name in (*ARM_JOINTS, *FINGER_JOINTS)
            if (joint := self.tree.get_joint_by_name(name)) is not None
        }

    def batch_joints(self, columns: Columns, header: Header, joints: ArmJoints, now_ns: int) -> None:
        """One transform row per arm joint per message, all on JOINTS_ENTITY; the fingers only when
        they move (they mostly rest open or closed)."""
        values = dict(zip(ARM_JOINTS, joints.positions_rad, strict=True))
        fingers = tuple(round(value, 4) for value in joints.finger_positions_m)  # 0.1 mm
        if fingers != self._fingers_logged:
            values.update(zip(FINGER_JOINTS, joints.finger_positions_m, strict=True))
            self._fingers_logged = fingers
        for name, joint in self._joints.items():
            if name not in values:
                continue
            value = values[name]
            if joint.joint_type != "continuous":  # the sim sits on its limits within float noise
                value = min(max(value, joint.limit_lower), joint.limit_upper)
            pose = joint_pose(joint, value)
            frames = (joint.parent_link, joint.child_link)
            columns.transform(JOINTS_ENTITY, ArmJoints.KEY, header.stamp_ns, header.seq, pose, now_ns, frames)

    def close(self) -> None:
        self._folder.cleanup()
