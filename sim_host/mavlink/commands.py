"""What a MAVLink message asks of the vehicle, checked field by field. Pure.

interpret() turns a message into an Intent for the sim to decide on (sim-host's tick: the same
safety rules, gate and commander as its Zenoh commands), or a Malformed naming the message and the
field, which is never acted on. The arm and gripper (documented in the README):
MAV_CMD_DO_SET_ACTUATOR's param1..3 are the arm's three joint targets, each -1..1 across the joint's
range (NaN: keep the joint's target); MAV_CMD_DO_GRIPPER's param2 is 1 to grab, 0 to release.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from schemas.messages import WORLD_LIMIT_M
from sim_host.mavlink import params, px4
from sim_host.mavlink.frames import enu_of_ned, yaw_enu_of_ned

# SET_POSITION_TARGET_LOCAL_NED type_mask bits: set = ignore that part.
IGNORE_POSITION = 0b111
IGNORE_VELOCITY = 0b111 << 3
IGNORE_ACCELERATION = 0b111 << 6
FORCE = 1 << 9
IGNORE_YAW = 1 << 10
ARM_JOINT_PARAMS = 3
AUTO_REQUESTS = {px4.SUB_LOITER: "hold", px4.SUB_TAKEOFF: "takeoff", px4.SUB_LAND: "land"}
MAX_SPEED_FIELD_MPS = 100.0  # a velocity beyond this is not a setpoint (the sim's limit is lower)


@dataclass(frozen=True, slots=True)
class ModeRequest:
    """A request of sim_host/safety.py (arm, disarm, takeoff, land, hold, resume) or 'offboard'."""

    request: str


@dataclass(frozen=True, slots=True)
class PositionTarget:
    """SET_POSITION_TARGET_LOCAL_NED in the world's ENU; yaw None: keep the heading."""

    position_enu_m: tuple[float, float, float]
    velocity_enu_mps: tuple[float, float, float]
    yaw_enu_rad: float | None


@dataclass(frozen=True, slots=True)
class ArmTargets:
    """DO_SET_ACTUATOR: each joint's target as -1..1 of its range, None to keep it."""

    normalised: tuple[float | None, float | None, float | None]


@dataclass(frozen=True, slots=True)
class Gripper:
    closed: bool


@dataclass(frozen=True, slots=True)
class SetParameter:
    name: str
    value: float


Intent = ModeRequest | PositionTarget | ArmTargets | Gripper | SetParameter


@dataclass(frozen=True, slots=True)
class Malformed:
    """A message that must not be acted on: which message and field, and why."""

    message: str
    field: str
    reason: str

    def text(self) -> str:
        return f"MAVLink {self.message}.{self.field}: {self.reason}"


@dataclass(frozen=True, slots=True)
class Unsupported:
    reason: str


Interpreted = Intent | Malformed | Unsupported


def _flag(message: str, field: str, value: float, meanings: dict[float, str]) -> float | Malformed:
    if value in meanings:
        return value
    expected = " or ".join(f"{k:g} ({v})" for k, v in meanings.items())
    return Malformed(message, field, f"{value}, expected {expected}")


def command(name: str, number: int, values: tuple[float, ...]) -> Interpreted:
    """A COMMAND_LONG / COMMAND_INT's command and its seven values (COMMAND_INT's x, y as given)."""
    p1, p2, p3, _p4, _p5, _p6, p7 = values
    if number == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
        checked = _flag(name, "param1", p1, {1.0: "arm", 0.0: "disarm"})
        return checked if isinstance(checked, Malformed) else ModeRequest("arm" if p1 else "disarm")
    if number == mavlink.MAV_CMD_NAV_TAKEOFF:
        if not math.isnan(p7):
            return Unsupported("a take-off altitude in the command: set MIS_TAKEOFF_ALT, send param7 NaN")
        return ModeRequest("takeoff")
    if number == mavlink.MAV_CMD_NAV_LAND:
        return ModeRequest("land")
    if number == mavlink.MAV_CMD_DO_SET_MODE:
        return _set_mode(name, p1, p2, p3)
    if number == mavlink.MAV_CMD_DO_SET_ACTUATOR:
        if not math.isnan(p7) and p7 != 0.0:  # the actuator set: the arm's joints are set 0's first three
            return Unsupported(f"actuator set {p7:g}: the arm's joints are set 0's param1..3")
        return _arm_targets(name, values)
    if number == mavlink.MAV_CMD_DO_GRIPPER:
        checked = _flag(name, "param2", p2, {1.0: "grab", 0.0: "release"})
        return checked if isinstance(checked, Malformed) else Gripper(p2 == 1.0)
    return Unsupported(f"command {number} is not supported by the sim")


def _set_mode(name: str, base: float, main: float, sub: float) -> Interpreted:
    if not all(math.isfinite(v) and v == int(v) for v in (base, main, sub)):
        return Malformed(name, "param1..3", f"base {base}, main {main}, sub {sub}: whole numbers")
    if not int(base) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return Unsupported("only PX4 custom modes (base mode with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)")
    main_mode, sub_mode = int(main), int(sub)
    if main_mode == px4.MAIN_OFFBOARD:
        return ModeRequest("offboard")
    if main_mode == px4.MAIN_AUTO and sub_mode in (px4.SUB_LOITER, px4.SUB_TAKEOFF, px4.SUB_LAND):
        return ModeRequest(AUTO_REQUESTS[sub_mode])
    flown = "OFFBOARD, AUTO.TAKEOFF, AUTO.LOITER and AUTO.LAND"
    return Unsupported(f"{px4.mode_name(main_mode, sub_mode)}: the sim flies {flown}")


def _arm_targets(name: str, values: tuple[float, ...]) -> Interpreted:
    targets: list[float | None] = []
    for index, value in enumerate(values[:ARM_JOINT_PARAMS]):
        if math.isnan(value):
            targets.append(None)
        elif -1.0 <= value <= 1.0:
            targets.append(value)
        else:
            why = f"{value}: a joint target is -1..1 of its range, or NaN"
            return Malformed(name, f"param{index + 1}", why)
    return ArmTargets((targets[0], targets[1], targets[2]))


def position_target(message: mavlink.MAVLink_set_position_target_local_ned_message) -> Interpreted:
    name = "SET_POSITION_TARGET_LOCAL_NED"
    if message.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
        frame = message.coordinate_frame
        return Malformed(name, "coordinate_frame", f"{frame}: only MAV_FRAME_LOCAL_NED (1)")
    mask = message.type_mask
    if mask & IGNORE_POSITION:
        return Unsupported("setpoints without a position: the sim flies position (+ velocity) targets")
    if mask & IGNORE_ACCELERATION != IGNORE_ACCELERATION or mask & FORCE:
        return Unsupported("acceleration or force setpoints: the sim flies position (+ velocity) targets")
    ned = (message.x, message.y, message.z)
    for field, value in zip("xyz", ned, strict=True):
        if not math.isfinite(value) or abs(value) > WORLD_LIMIT_M:
            return Malformed(name, field, f"{value} m: finite, within ±{WORLD_LIMIT_M:g} m")
    velocity_ned = (0.0, 0.0, 0.0)
    if not mask & IGNORE_VELOCITY:
        velocity_ned = (message.vx, message.vy, message.vz)
        for field, value in zip(("vx", "vy", "vz"), velocity_ned, strict=True):
            if not math.isfinite(value) or abs(value) > MAX_SPEED_FIELD_MPS:
                return Malformed(name, field, f"{value} m/s: finite, within ±{MAX_SPEED_FIELD_MPS:g} m/s")
    yaw = None
    if not mask & IGNORE_YAW:
        if not math.isfinite(message.yaw):
            return Malformed(name, "yaw", f"{message.yaw} rad: finite")
        yaw = yaw_enu_of_ned(message.yaw)
    return PositionTarget(enu_of_ned(ned), enu_of_ned(velocity_ned), yaw)


def parameter_set(message: mavlink.MAVLink_param_set_message) -> Interpreted:
    name = param_name(message.param_id)
    parameter = params.BY_NAME.get(name)
    if parameter is None:
        return Malformed("PARAM_SET", "param_id", f"'{name}' is not a parameter of the sim")
    value = decoded_value(message.param_value, message.param_type)
    refusal = parameter.refusal(value)
    if refusal is not None:
        return Malformed("PARAM_SET", "param_value", refusal)
    return SetParameter(name, value)


def param_name(raw: str | bytes) -> str:
    text = raw.decode("utf-8", "replace") if isinstance(raw, bytes) else raw
    return text.split("\x00", 1)[0]


def decoded_value(value: float, param_type: int) -> float:
    """A PARAM_SET value: REAL32 as sent; INT32 bytewise in the float (PX4's way)."""
    if param_type == mavlink.MAV_PARAM_TYPE_INT32:
        return float(struct.unpack("<i", struct.pack("<f", value))[0])
    return value


def encoded_value(value: float, integer: bool) -> tuple[float, int]:
    """(param_value, param_type) of a PARAM_VALUE: INT32 bytewise in the float, as PX4 sends it."""
    if integer:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0], mavlink.MAV_PARAM_TYPE_INT32
    return value, mavlink.MAV_PARAM_TYPE_REAL32
