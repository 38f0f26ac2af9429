"""The robot drawn from the URDF the sim serves, animated from vehicle/pose and arm/joints."""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.urdf as rru
from numpy.typing import NDArray

from avatar_host.columns import Columns
from avatar_host.recording import read_transforms
from avatar_host.world import FRAMES_ENTITY, WORLD_FRAME
from schemas import ArmJoints, Header, VehiclePose
from schemas.vehicle_limits import ARM_JOINTS, FINGER_JOINTS

ROBOT_PREFIX = "robot"
ROOT_FRAME = "base_link"  # the shipped model's root link; a served URDF names its own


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


@dataclass(frozen=True, slots=True)
class MovingJoint:
    """What a URDF joint's transform needs, read from the URDF once: its frames, kind, axis, limits
    and origin (translation, m; quaternion [x, y, z, w])."""

    frames: tuple[str, str]  # (parent link, child link)
    kind: str
    axis: tuple[float, float, float]
    lower: float
    upper: float
    translation_m: tuple[float, float, float]
    origin_xyzw: tuple[float, float, float, float]

    @classmethod
    def of(cls, joint: rru.UrdfJoint) -> MovingJoint:
        roll, pitch, yaw = joint.origin_rpy
        origin = _quaternion_multiply(
            _quaternion_multiply(_axis_angle((0.0, 0.0, 1.0), yaw), _axis_angle((0.0, 1.0, 0.0), pitch)),
            _axis_angle((1.0, 0.0, 0.0), roll),
        )
        x, y, z = joint.origin_xyz
        ax, ay, az = joint.axis
        frames = (joint.parent_link, joint.child_link)
        return cls(
            frames, joint.joint_type, (ax, ay, az), joint.limit_lower, joint.limit_upper, (x, y, z), origin
        )

    def pose(self, value: float) -> tuple[float, ...]:
        """Parent → child link transform at `value` (rad or m; held within the limits, as the sim
        sits on them within float noise): translation then quaternion [x, y, z, w], as
        `UrdfJoint.compute_transform` gives it (origin, then the motion)."""
        if self.kind != "continuous":
            value = min(max(value, self.lower), self.upper)
        if self.kind == "prismatic":
            moved = _rotate(self.origin_xyzw, tuple(a * value for a in self.axis))
            return (*(t + m for t, m in zip(self.translation_m, moved, strict=True)), *self.origin_xyzw)
        if self.kind in ("revolute", "continuous"):
            return (
                *self.translation_m,
                *_quaternion_multiply(self.origin_xyzw, _axis_angle(self.axis, value)),
            )
        return (*self.translation_m, *self.origin_xyzw)


def batch_base(columns: Columns, header: Header, pose: VehiclePose, root_frame: str, now_ns: int) -> None:
    """The world → robot base transform, as a row of the batched columns."""
    pose_m = (*pose.position_enu_m, *pose.orientation_xyzw)
    columns.transform(FRAMES_ENTITY, header.stamp_ns, pose_m, (WORLD_FRAME, root_frame), now_ns)


def read_base(
    path: Path, root_frame: str = ROOT_FRAME
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """The vehicle's poses in a recording: stamps (ns), positions (Nx3, m), quaternions (Nx4)."""
    return read_transforms(path, f"/{FRAMES_ENTITY}", root_frame)


class RobotView:
    """Logs the URDF once (static) and one transform row per moving joint per arm/joints message."""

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
            name: MovingJoint.of(joint)
            for name in (*ARM_JOINTS, *FINGER_JOINTS)
            if (joint := self.tree.get_joint_by_name(name)) is not None
        }

    def batch_joints(self, columns: Columns, header: Header, joints: ArmJoints, now_ns: int) -> None:
        """One transform row per arm joint per message, on FRAMES_ENTITY; the fingers only when they
        move (they mostly rest open or closed)."""
        values = dict(zip(ARM_JOINTS, joints.positions_rad, strict=True))
        fingers = tuple(round(value, 4) for value in joints.finger_positions_m)  # 0.1 mm
        if fingers != self._fingers_logged:
            values.update(zip(FINGER_JOINTS, joints.finger_positions_m, strict=True))
            self._fingers_logged = fingers
        for name, joint in self._joints.items():
            if name not in values:
                continue
            columns.transform(FRAMES_ENTITY, header.stamp_ns, joint.pose(values[name]), joint.frames, now_ns)

    def close(self) -> None:
        self._folder.cleanup()
