"""What the avatar logs besides the robot and world: plots, setpoint, trail, freshness, events.

Every state message is logged at its publisher's stamp on the `stamp` timeline and at its header
seq on its key's `seq/<key>` timeline (see `at_message`).
"""

from __future__ import annotations

import math

import numpy as np
import rerun as rr

from avatar_host.columns import Columns
from avatar_host.recording import STAMP_TIMELINE, seq_timeline
from avatar_host.recording import delay_entity as delay_entity
from schemas import ArmCommand, ArmJoints, Header, Setpoint, VehiclePose

POSITION_PLOT = "plots/position_m"
SETPOINT_PLOT = "plots/setpoint_m"
ATTITUDE_PLOT = "plots/attitude_deg"
JOINTS_PLOT = "plots/joints_rad"
JOINT_COMMANDS_PLOT = "plots/joint_commands_rad"
PROCESSING_PLOT = "processing_ms"  # the avatar's own delay (taken in → logged), per rate period
PROCESSING_SERIES = ("p50", "p99", "max")
SETPOINT_MARKER = "world/setpoint"
TRAIL = "world/trail"
FRESHNESS = "world/freshness"
EVENTS = "events"
CAMERA = "camera"
CAMERA_MOUNT_FRAME = "onboard_camera_mount"
CAMERA_IMAGE_FRAME = "onboard_camera"
JOINT_NAMES = ("arm_yaw", "arm_pitch", "wrist")


def rate_entity(key: str) -> str:
    return f"rate_hz/{key}"


def gaps_entity(key: str) -> str:
    return f"gaps/{key}"


def at_stamp(rec: rr.RecordingStream, stamp_ns: int) -> None:
    rec.set_time(STAMP_TIMELINE, timestamp=np.datetime64(stamp_ns, "ns"))


def at_message(rec: rr.RecordingStream, key: str, stamp_ns: int, seq: int) -> None:
    """Log the next rows as one message of `key`: at its stamp and at its seq on `seq/<key>`.
    Call end_message after its last row, so other rows do not carry that seq (≈ 3 µs in all)."""
    at_stamp(rec, stamp_ns)
    rec.set_time(seq_timeline(key), sequence=seq)


def end_message(rec: rr.RecordingStream, key: str) -> None:
    rec.disable_timeline(seq_timeline(key))


def log_series_styles(rec: rr.RecordingStream) -> None:
    """Names of the lines in each multi-series plot, logged once."""
    axes = ["x", "y", "z"]
    rec.log(POSITION_PLOT, rr.SeriesLines(names=axes), static=True)
    rec.log(SETPOINT_PLOT, rr.SeriesLines(names=[f"{a} setpoint" for a in axes]), static=True)
    rec.log(ATTITUDE_PLOT, rr.SeriesLines(names=["roll", "pitch", "yaw"]), static=True)
    rec.log(JOINTS_PLOT, rr.SeriesLines(names=list(JOINT_NAMES)), static=True)
    rec.log(JOINT_COMMANDS_PLOT, rr.SeriesLines(names=[f"{n} command" for n in JOINT_NAMES]), static=True)
    rec.log(
        PROCESSING_PLOT, rr.SeriesLines(names=[f"processing {s}" for s in PROCESSING_SERIES]), static=True
    )


def processing_ms(delays_ns: list[int]) -> list[float]:
    """p50, p99 and max of the avatar's processing delays over one period, ms."""
    p50, p99 = np.percentile(delays_ns, [50, 99])
    return [float(p50) * 1e-6, float(p99) * 1e-6, max(delays_ns) * 1e-6]


def log_onboard_camera(rec: rr.RecordingStream, base_frame: str) -> None:
    """A camera on the body's nose looking forward and 30° down: the robot's own view of the scene."""
    pitch_down_rad = math.radians(30.0)
    rec.log(
        f"{CAMERA}/mount",
        rr.Transform3D(
            translation=[0.17, 0.0, -0.05],
            quaternion=rr.Quaternion(
                xyzw=[0.0, math.sin(pitch_down_rad / 2), 0.0, math.cos(pitch_down_rad / 2)]
            ),
            parent_frame=base_frame,
            child_frame=CAMERA_MOUNT_FRAME,
        ),
        static=True,
    )
    rec.log(
        CAMERA,
        rr.Pinhole(
            fov_y=1.0,
            aspect_ratio=4 / 3,
            width=640,
            height=480,
            camera_xyz=rr.ViewCoordinates.FLU,
            parent_frame=CAMERA_MOUNT_FRAME,
            child_frame=CAMERA_IMAGE_FRAME,
            image_plane_distance=0.3,
        ),
        rr.CoordinateFrame(CAMERA_IMAGE_FRAME),
        static=True,
    )


def attitude_deg(q_xyzw: tuple[float, ...]) -> list[float]:
    """Roll, pitch, yaw (ZYX Euler angles) of a body → world quaternion, degrees."""
    x, y, z, w = q_xyzw
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return [math.degrees(roll), math.degrees(pitch), math.degrees(yaw)]


def batch_pose_plots(columns: Columns, header: Header, pose: VehiclePose, now_ns: int) -> None:
    stamp_ns, seq, key = header.stamp_ns, header.seq, VehiclePose.KEY
    columns.scalars(POSITION_PLOT, key, stamp_ns, seq, pose.position_enu_m, now_ns)
    columns.scalars(ATTITUDE_PLOT, key, stamp_ns, seq, attitude_deg(pose.orientation_xyzw), now_ns)


def batch_joint_plots(columns: Columns, header: Header, joints: ArmJoints, now_ns: int) -> None:
    columns.scalars(JOINTS_PLOT, ArmJoints.KEY, header.stamp_ns, header.seq, joints.positions_rad, now_ns)


def log_setpoint(rec: rr.RecordingStream, setpoint: Setpoint) -> None:
    rec.log(SETPOINT_PLOT, rr.Scalars(list(setpoint.position_enu_m)))
    rec.log(
        SETPOINT_MARKER,
        rr.Points3D([setpoint.position_enu_m], radii=[0.04], colors=[[255, 200, 0]], labels=["setpoint"]),
    )


def log_arm_command(rec: rr.RecordingStream, command: ArmCommand) -> None:
    rec.log(JOINT_COMMANDS_PLOT, rr.Scalars(list(command.joint_positions_rad)))


def log_trail(rec: rr.RecordingStream, positions_m: list[tuple[float, ...]]) -> None:
    """The recent path, fading from transparent (oldest) to opaque (newest)."""
    count = len(positions_m)
    alphas = np.linspace(20, 255, count).astype(int) if count else np.zeros(0, dtype=int)
    colors = [[60, 160, 255, int(a)] for a in alphas]
    rec.log(TRAIL, rr.Points3D(positions_m, radii=[0.01], colors=colors))


def log_freshness(rec: rr.RecordingStream, position_m: tuple[float, ...], stale: bool, age_s: float) -> None:
    label = f"STALE: no state for {age_s:.1f} s" if stale else f"live ({age_s * 1e3:.0f} ms)"
    color = [230, 40, 40] if stale else [40, 200, 80]
    above = (position_m[0], position_m[1], position_m[2] + 0.35)
    rec.log(FRESHNESS, rr.Points3D([above], radii=[0.03], colors=[color], labels=[label], show_labels=True))


def log_event(rec: rr.RecordingStream, stamp_ns: int, text: str, level: str = "INFO") -> None:
    at_stamp(rec, stamp_ns)
    rec.log(EVENTS, rr.TextLog(text, level=level))
