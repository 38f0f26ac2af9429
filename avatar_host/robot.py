"""The robot drawn from the URDF the sim serves, animated from vehicle/pose and arm/joints."""

from __future__ import annotations

import tempfile
from pathlib import Path

import rerun as rr
import rerun.urdf as rru

from schemas import ArmJoints, VehiclePose

ROBOT_PREFIX = "robot"
BASE_ENTITY = "world/vehicle"  # holds the world → base_link transform
WORLD_FRAME = "tf#/world"  # the implicit frame of the "world" entity, where the scenery lives
ARM_JOINTS = ("arm_yaw", "arm_pitch", "wrist")
FINGER_JOINTS = ("finger_left", "finger_right")


def joint_entity(name: str) -> str:
    return f"{ROBOT_PREFIX}/joints/{name}"


def log_base(rec: rr.RecordingStream, pose: VehiclePose, root_frame: str) -> None:
    """The world → robot base transform (a named-frame edge into the URDF's root link)."""
    rec.log(
        BASE_ENTITY,
        rr.Transform3D(
            translation=pose.position_enu_m,
            quaternion=rr.Quaternion(xyzw=pose.orientation_xyzw),
            parent_frame=WORLD_FRAME,
            child_frame=root_frame,
        ),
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

    def log_joints(self, joints: ArmJoints) -> None:
        """One transform per arm joint per message; the fingers only when they move (they mostly
        rest open or closed, and each transform costs ~60 us to log)."""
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
            self._rec.log(joint_entity(name), joint.compute_transform(value))

    def close(self) -> None:
        self._folder.cleanup()
