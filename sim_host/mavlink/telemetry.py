"""What the vehicle streams on MAVLink, built from a snapshot of the sim. Pure: message objects
(pymavlink's), no I/O. Each stream has its PX4-like rate; SET_MESSAGE_INTERVAL changes it."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from sim_host.mavlink import arm_array, px4
from sim_host.mavlink.arm_array import ArmState
from sim_host.mavlink.frames import (
    Home,
    Quadruple,
    Triple,
    euler_of,
    frd_of_flu,
    ned_of_enu,
    quaternion_ned_frd,
)

# The sensors a PX4 multicopter reports (SYS_STATUS), all present, enabled and healthy in the sim;
# with PREARM_CHECK, MAVSDK's health is all ok and the vehicle armable. (No RC receiver: none here.)
SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_VISION_POSITION
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_PREARM_CHECK
)
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
)
# The battery is not simulated: a full 4S pack, its current unknown (-1), as the docs say.
BATTERY_CELL_MV = 4_150
BATTERY_CELLS = 4
LANDED = {"disarmed": 1, "armed": 1, "takeoff": 3, "flying": 2, "landing": 4}  # MAV_LANDED_STATE


@dataclass(frozen=True, slots=True)
class Snapshot:
    """The sim as the MAVLink link reports it, taken by the tick."""

    sim_time_s: float
    position_enu_m: Triple
    velocity_enu_mps: Triple
    orientation_xyzw: Quadruple
    rates_flu_rps: Triple
    mode: str  # sim_host/safety.py's flight mode
    offboard: bool
    on_ground: bool
    arm: ArmState
    errors: int = 0  # bad MAVLink datagrams and messages so far (SYS_STATUS errors_comm)

    @property
    def armed(self) -> bool:
        return self.mode != "disarmed"

    @property
    def boot_ms(self) -> int:
        return int(self.sim_time_s * 1e3)


def heartbeat(s: Snapshot, home: Home) -> mavlink.MAVLink_message:
    armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if s.armed else 0
    status = mavlink.MAV_STATE_ACTIVE if s.armed else mavlink.MAV_STATE_STANDBY
    mode = px4.shown_mode(s.mode, s.offboard)
    kind, autopilot = mavlink.MAV_TYPE_HEXAROTOR, mavlink.MAV_AUTOPILOT_PX4
    return mavlink.MAVLink_heartbeat_message(
        kind, autopilot, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | armed, mode, status, 3
    )


def sys_status(s: Snapshot, home: Home) -> mavlink.MAVLink_message:
    voltage_mv = BATTERY_CELL_MV * BATTERY_CELLS
    return mavlink.MAVLink_sys_status_message(
        SENSORS, SENSORS, SENSORS, 0, voltage_mv, -1, 100, 0, min(s.errors, 65535), 0, 0, 0, 0
    )


def battery_status(s: Snapshot, home: Home) -> mavlink.MAVLink_message:
    cells = [BATTERY_CELL_MV] * BATTERY_CELLS + [65535] * 6
    return mavlink.MAVLink_battery_status_message(
        0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767, cells, -1, -1, -1, 100
    )


def attitude(s: Snapshot, home: Home) -> mavlink.MAVLink_message:
    roll, pitch, yaw = euler_of(quaternion_ned_frd(s.orientation_xyzw))
    p, q, r = frd_of_flu(s.rates_flu_rps)
    return mavlink.MAVLink_attitude_message(s.boot_ms, roll, pitch, yaw, p, q, r)


def attitude_quaternion(s: Snapshot, home: Home) -> mavlink.MAVLink_message:
    w, x, y, z = quaternion_ned_frd(s.orientation_xyzw)
    p, q, r = frd_of_flu(s.rates_flu_rps)
    return mavlink.MAVLink_attitude_quaternion_message(s.boot_ms, w, x, y, z, p, q, r, [0.0] * 4)


def local_position_ned(s: Snapshot, home: Home) -> mavlink.MAVLink_message:
    x, y, z = ned_of_enu(s.position_enu_m)
    vx, vy, vz = ned_of_enu(s.velocity_enu_mps)
    return mavlink.MAVLink_local_position_ned_message(s.boot_ms, x, y, z, vx, vy, vz)


def global_position_int(s: Snapshot, home: Home) -> mavlink.MAVLink_message:
    ned = ned_of_enu(s.position_enu_m)
    latitude, longitude, altitude = home.geodetic(ned)
    vx, vy, vz = ned_of_enu(s.velocity_enu_mps)
    yaw_ned = euler_of(quaternion_ned_frd(s.orientation_xyzw))[2]
    heading_cdeg = round(math.degrees(yaw_ned) % 360.0 * 100) % 36000
    return mavlink.MAVLink_global_position_int_message(
        s.boot_ms, round(latitude * 1e7), round(longitude * 1e7), round(altitude * 1e3),
        round(-ned[2] * 1e3), round(vx * 100), round(vy * 100), round(vz * 100), heading_cdeg,
    )  # fmt: skip


def home_position(s: Snapshot, home: Home) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_home_position_message(
        round(home.latitude_deg * 1e7), round(home.longitude_deg * 1e7), round(home.altitude_m * 1e3),
        0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0,
    )  # fmt: skip


def landed_state(s: Snapshot) -> int:
    """MAV_LANDED_STATE: on the ground (the land detector's) unless taking off, else by the mode."""
    if s.on_ground and s.mode != "takeoff":
        return int(mavlink.MAV_LANDED_STATE_ON_GROUND)
    return LANDED[s.mode]


def extended_sys_state(s: Snapshot, home: Home) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, landed_state(s))


def arm_joints(s: Snapshot, home: Home) -> mavlink.MAVLink_message:
    """The arm's joints as this project's DEBUG_FLOAT_ARRAY 'arm' (sim_host/mavlink/arm_array.py)."""
    data = arm_array.pack(s.arm)
    return mavlink.MAVLink_debug_float_array_message(
        s.boot_ms * 1000, arm_array.NAME.encode(), arm_array.ARRAY_ID, data
    )


def autopilot_version(s: Snapshot, home: Home) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_autopilot_version_message(
        CAPABILITIES, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0, [0] * 18
    )


Builder = Callable[[Snapshot, Home], mavlink.MAVLink_message]
# Streamed at these rates (Hz; PX4 SITL's onboard link is alike); the others are sent when asked for.
STREAMS: dict[int, tuple[Builder, float]] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: (heartbeat, 1.0),
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: (sys_status, 1.0),
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: (battery_status, 0.5),
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: (extended_sys_state, 5.0),
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: (home_position, 0.5),
    mavlink.MAVLINK_MSG_ID_ATTITUDE: (attitude, 50.0),
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: (attitude_quaternion, 50.0),
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: (local_position_ned, 30.0),
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: (global_position_int, 30.0),
    mavlink.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY: (arm_joints, 50.0),
}
ON_REQUEST: dict[int, Builder] = {
    **{message_id: builder for message_id, (builder, _) in STREAMS.items()},
    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
}
