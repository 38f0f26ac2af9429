"""PX4's telemetry as the bus's messages, and the bus's commands as MAVLink. Pure.

Frames as sim-host --mavlink has them (sim_host/mavlink/frames.py): MAVLink's local NED about the
vehicle's local origin is the world's ENU, north = y, east = x, down = -z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from schemas import CommandRef, Setpoint, VehiclePose
from sim_host.mavlink import px4
from sim_host.mavlink.frames import enu_of_ned, frd_of_flu, ned_of_enu, quaternion_enu_flu, yaw_ned_of_enu

POSITION_AND_YAW = 0b0000_1001_1111_1000  # SET_POSITION_TARGET_LOCAL_NED type_mask: x y z yaw (MAVSDK's)
POSITION_VELOCITY_AND_YAW = 0b0000_1001_1100_0000  # ... and vx vy vz as feed-forward
QUATERNION_TOLERANCE = 1e-3  # |q| this far from 1 is not an attitude


@dataclass(frozen=True, slots=True)
class Attitude:
    """ATTITUDE_QUATERNION: FRD → NED [w, x, y, z] and body rates FRD, rad/s."""

    q_wxyz: tuple[float, float, float, float]
    rates_frd_rps: tuple[float, float, float]


def attitude(message: mavlink.MAVLink_attitude_quaternion_message) -> Attitude | str:
    """The attitude, or why it is not one (a field that is NaN, a quaternion not of unit length)."""
    q = (message.q1, message.q2, message.q3, message.q4)
    rates = (message.rollspeed, message.pitchspeed, message.yawspeed)
    if not all(math.isfinite(v) for v in (*q, *rates)):
        return f"ATTITUDE_QUATERNION: not finite: q {q}, rates {rates}"
    norm = math.sqrt(sum(v * v for v in q))
    if abs(norm - 1.0) > QUATERNION_TOLERANCE:
        return f"ATTITUDE_QUATERNION.q: |q| = {norm:.4f}, not a rotation"
    return Attitude((q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm), rates)


def pose(
    local: mavlink.MAVLink_local_position_ned_message,
    attitude_now: Attitude,
    reflects: CommandRef | None,
) -> VehiclePose:
    """vehicle/pose of PX4's local position and attitude (the codec checks every field on encode
    and decode: a publisher checks it by decoding what it would send, see Bridge)."""
    position = enu_of_ned((local.x, local.y, local.z))
    velocity = enu_of_ned((local.vx, local.vy, local.vz))
    rates_flu = frd_of_flu(attitude_now.rates_frd_rps)
    orientation = quaternion_enu_flu(attitude_now.q_wxyz)
    return VehiclePose(position, orientation, velocity, rates_flu, local.time_boot_ms * 1e-3, reflects)


@dataclass(frozen=True, slots=True)
class Flight:
    """What PX4's heartbeat and landed state say, in the bus's words (vehicle/status' mode)."""

    mode: str
    armed: bool
    offboard: bool
    px4_mode: str  # PX4's own name of its mode, for the log


def flight(heartbeat: mavlink.MAVLink_heartbeat_message, landed_state: int) -> Flight:
    armed = bool(heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    custom = heartbeat.custom_mode
    main, sub = (custom >> 16) & 0xFF, (custom >> 24) & 0xFF
    name = px4.mode_name(main, sub)
    offboard = armed and main == px4.MAIN_OFFBOARD
    if not armed:
        return Flight("disarmed", False, False, name)
    if main == px4.MAIN_AUTO and sub == px4.SUB_TAKEOFF:
        return Flight("takeoff", True, False, name)
    if (main == px4.MAIN_AUTO and sub == px4.SUB_LAND) or landed_state == mavlink.MAV_LANDED_STATE_LANDING:
        return Flight("landing", True, False, name)
    if landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
        return Flight("armed", True, offboard, name)
    return Flight("flying", True, offboard, name)


def position_target(
    setpoint: Setpoint, boot_ms: int
) -> mavlink.MAVLink_set_position_target_local_ned_message:
    """An operator's setpoint as PX4's offboard position target (position, velocity, yaw; NED)."""
    north, east, down = ned_of_enu(tuple(setpoint.position_enu_m))  # type: ignore[arg-type]
    v_north, v_east, v_down = ned_of_enu(tuple(setpoint.velocity_enu_mps))  # type: ignore[arg-type]
    return mavlink.MAVLink_set_position_target_local_ned_message(
        boot_ms, px4.SYSTEM_ID, px4.COMPONENT_ID, mavlink.MAV_FRAME_LOCAL_NED, POSITION_VELOCITY_AND_YAW,
        north, east, down, v_north, v_east, v_down, 0.0, 0.0, 0.0, yaw_ned_of_enu(setpoint.yaw_rad), 0.0,
    )  # fmt: skip


def command(number: int, *params: float) -> mavlink.MAVLink_command_long_message:
    """A COMMAND_LONG to the autopilot; params not given are NaN (PX4: use its default)."""
    values = (*params, *[math.nan] * (7 - len(params)))
    return mavlink.MAVLink_command_long_message(px4.SYSTEM_ID, px4.COMPONENT_ID, number, 0, *values)


def set_mode(main: int, sub: int = 0) -> mavlink.MAVLink_command_long_message:
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    return command(mavlink.MAV_CMD_DO_SET_MODE, float(base), float(main), float(sub))


def mode_request(request: str) -> mavlink.MAVLink_command_long_message | None:
    """The MAVLink command of a cmd/mode request ('resume' has none: the bridge re-engages OFFBOARD)."""
    if request in ("arm", "disarm"):
        return command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if request == "arm" else 0.0, 0.0)
    if request == "takeoff":
        return command(mavlink.MAV_CMD_NAV_TAKEOFF)
    if request == "land":
        return command(mavlink.MAV_CMD_NAV_LAND)
    if request == "hold":
        return set_mode(px4.MAIN_AUTO, px4.SUB_LOITER)
    return None


RESULTS = {
    mavlink.MAV_RESULT_ACCEPTED: "accepted",
    mavlink.MAV_RESULT_TEMPORARILY_REJECTED: "temporarily rejected",
    mavlink.MAV_RESULT_DENIED: "denied",
    mavlink.MAV_RESULT_UNSUPPORTED: "unsupported",
    mavlink.MAV_RESULT_FAILED: "failed",
}
