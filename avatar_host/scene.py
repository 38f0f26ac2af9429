"""What the avatar logs to Rerun for each message: entity paths, archetypes, and the message's time."""

from __future__ import annotations

import numpy as np
import rerun as rr

from avatar_host.recording import STAMP_TIMELINE
from schemas import ArmJoints, VehiclePose, VehicleStatus
from schemas.bus import Received

VEHICLE_ENTITY = "world/vehicle"
JOINTS_ENTITY = "arm/joints_rad"
EVENTS_ENTITY = "events"
JOINT_NAMES = ("arm_yaw", "arm_pitch", "wrist")


def delay_entity(key: str) -> str:
    return f"delay_ms/{key}"


def log_static_scene(rec: rr.RecordingStream) -> None:
    """World frame, ground and the vehicle's body, logged once."""
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(
        "world/ground",
        rr.Boxes3D(
            centers=[[0.0, 0.0, -0.005]],
            half_sizes=[[10.0, 10.0, 0.005]],
            colors=[[90, 110, 90]],
            fill_mode="solid",
        ),
        static=True,
    )
    rec.log(
        f"{VEHICLE_ENTITY}/body",
        rr.Boxes3D(half_sizes=[[0.15, 0.15, 0.04]], colors=[[40, 40, 50]], fill_mode="solid"),
        static=True,
    )
    rec.log(JOINTS_ENTITY, rr.SeriesLines(names=list(JOINT_NAMES)), static=True)


def _at_stamp(rec: rr.RecordingStream, stamp_ns: int) -> None:
    rec.set_time(STAMP_TIMELINE, timestamp=np.datetime64(stamp_ns, "ns"))


def log_delay(
    rec: rr.RecordingStream,
    key: str,
    message: Received[VehiclePose] | Received[ArmJoints] | Received[VehicleStatus],
) -> None:
    rec.log(delay_entity(key), rr.Scalars([message.delay_ns * 1e-6]))


def log_pose(rec: rr.RecordingStream, message: Received[VehiclePose]) -> None:
    pose = message.body
    _at_stamp(rec, message.header.stamp_ns)
    rec.log(
        VEHICLE_ENTITY,
        rr.Transform3D(translation=pose.position_enu_m, quaternion=rr.Quaternion(xyzw=pose.orientation_xyzw)),
    )
    log_delay(rec, VehiclePose.KEY, message)


def log_joints(rec: rr.RecordingStream, message: Received[ArmJoints]) -> None:
    _at_stamp(rec, message.header.stamp_ns)
    rec.log(JOINTS_ENTITY, rr.Scalars(list(message.body.positions_rad)))
    log_delay(rec, ArmJoints.KEY, message)


def log_status(rec: rr.RecordingStream, message: Received[VehicleStatus], previous_mode: str) -> None:
    _at_stamp(rec, message.header.stamp_ns)
    if message.body.mode != previous_mode:
        rec.log(EVENTS_ENTITY, rr.TextLog(f"vehicle mode: {message.body.mode}", level="INFO"))
    log_delay(rec, VehicleStatus.KEY, message)


def log_event(rec: rr.RecordingStream, stamp_ns: int, text: str, level: str = "INFO") -> None:
    _at_stamp(rec, stamp_ns)
    rec.log(EVENTS_ENTITY, rr.TextLog(text, level=level))
